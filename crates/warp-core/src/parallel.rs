//! Running work on a rayon pool with a chosen number of threads.
//!
//! Every batch entry point (warp plans, rollouts) takes `num_threads: Option<usize>`; `None` means all
//! cores. Pools are built once per thread count and cached for the life of the process, so a caller (or a
//! benchmark comparing 1 thread with all cores) can switch counts freely without rebuilding pools or
//! touching rayon's global pool.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use rayon::ThreadPool;

use crate::error::{Error, Result};

/// The number of cores the OS lets this process use (at least 1).
pub fn available_threads() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

/// The thread count `num_threads` stands for: `None` → [`available_threads`]; `Some(0)` is an error
/// naming `num_threads`.
pub fn resolve_threads(num_threads: Option<usize>) -> Result<usize> {
    match num_threads {
        None => Ok(available_threads()),
        Some(0) => Err(Error::arg("num_threads", "must be at least 1 (or None for all cores)")),
        Some(n) => Ok(n),
    }
}

/// The cached pool with `n ≥ 1` threads, built on first use.
pub fn pool(n: usize) -> Result<Arc<ThreadPool>> {
    static POOLS: OnceLock<Mutex<HashMap<usize, Arc<ThreadPool>>>> = OnceLock::new();
    let pools = POOLS.get_or_init(|| Mutex::new(HashMap::new()));
    // A panic while holding the lock cannot leave the map inconsistent (insert is the only mutation).
    let mut pools = pools.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(p) = pools.get(&n) {
        return Ok(p.clone());
    }
    let p = rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .thread_name(move |i| format!("dexwarp-{n}-{i}"))
        .build()
        .map_err(|e| Error::arg("num_threads", format!("cannot start a pool of {n} threads: {e}")))?;
    let p = Arc::new(p);
    pools.insert(n, p.clone());
    Ok(p)
}

/// Runs `f` inside the pool for `num_threads` (see [`resolve_threads`]): rayon parallel iterators used in
/// `f` run on that many threads. Results do not depend on the count for work that is deterministic per item.
pub fn install<R, F>(num_threads: Option<usize>, f: F) -> Result<R>
where
    R: Send,
    F: FnOnce() -> R + Send,
{
    let n = resolve_threads(num_threads)?;
    Ok(pool(n)?.install(f))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rayon::prelude::*;

    #[test]
    fn runs_on_the_requested_number_of_threads() {
        assert_eq!(install(Some(1), rayon::current_num_threads).unwrap(), 1);
        assert_eq!(install(Some(3), rayon::current_num_threads).unwrap(), 3);
        assert_eq!(install(None, rayon::current_num_threads).unwrap(), available_threads());
        let name = install(Some(2), || std::thread::current().name().map(str::to_owned)).unwrap();
        assert!(name.unwrap().starts_with("dexwarp-2-"));
    }

    #[test]
    fn pools_are_cached() {
        assert!(Arc::ptr_eq(&pool(2).unwrap(), &pool(2).unwrap()));
        assert!(!Arc::ptr_eq(&pool(2).unwrap(), &pool(1).unwrap()));
    }

    #[test]
    fn zero_threads_is_an_error() {
        let msg = install(Some(0), || ()).unwrap_err().to_string();
        assert!(msg.starts_with("num_threads: must be at least 1"), "{msg}");
    }

    #[test]
    fn parallel_work_matches_serial() {
        let serial: Vec<f64> = (0..1000).map(|i| (i as f64).sqrt()).collect();
        for n in [Some(1), Some(2), None] {
            let par: Vec<f64> = install(n, || (0..1000).into_par_iter().map(|i| (i as f64).sqrt()).collect()).unwrap();
            assert_eq!(par, serial);
        }
    }
}
