//! `cargo run --release --example membrane_bench [POINTS] [REPEATS]`: median cost of the
//! semi-implicit membrane solve, PETSc (per-step Mat + KSP + MUMPS) against the banded LU.

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let points = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(300);
    let repeats = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(200);
    let petsc = capflow::petsc::Petsc::init(&[], "").expect("PETSc");
    let r = capflow::bench::bench_membrane(points, repeats).expect("bench");
    println!("{}", serde_json::to_string_pretty(&r).unwrap());
    drop(petsc);
}
