# Sourced by the scripts: MPI as root, one BLAS thread per rank, HDF5 files readable while a run
# writes them (ParaView, the restart test).
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
export HDF5_USE_FILE_LOCKING=FALSE
