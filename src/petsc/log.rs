//! capflow's phases as PETSc log stages: `-log_view` reports the time, flops and messages of
//! each phase per rank (set-up, single-phase reference, fluid step, coupling, membrane,
//! output) beside PETSc's own events.

use super::error::check;
use super::sys;
use std::collections::HashMap;
use std::ffi::CString;
use std::sync::Mutex;

/// Registered stages by name (a stage is registered once per process).
static STAGES: Mutex<Option<HashMap<&'static str, sys::PetscLogStage>>> = Mutex::new(None);

/// A pushed log stage; popped when dropped.
pub struct StageGuard {
    pushed: bool,
}

/// Push the log stage `name` (registered on first use) until the guard is dropped. Logging
/// failures are not errors of the run: the guard then does nothing.
pub fn stage(name: &'static str) -> StageGuard {
    let id = {
        let mut map = STAGES.lock().unwrap_or_else(|p| p.into_inner());
        let map = map.get_or_insert_with(HashMap::new);
        match map.get(name) {
            Some(&id) => Some(id),
            None => register(name).inspect(|&id| {
                map.insert(name, id);
            }),
        }
    };
    // SAFETY: `id` came from PetscLogStageRegister.
    let pushed = id.is_some_and(|id| check(unsafe { sys::PetscLogStagePush(id) }).is_ok());
    StageGuard { pushed }
}

fn register(name: &str) -> Option<sys::PetscLogStage> {
    let c = CString::new(name).ok()?;
    let mut id: sys::PetscLogStage = 0;
    // SAFETY: valid C string and out-pointer.
    check(unsafe { sys::PetscLogStageRegister(c.as_ptr(), &mut id) }).ok()?;
    Some(id)
}

impl Drop for StageGuard {
    fn drop(&mut self) {
        if self.pushed {
            // SAFETY: pops the stage this guard pushed.
            let _ = check(unsafe { sys::PetscLogStagePop() });
        }
    }
}
