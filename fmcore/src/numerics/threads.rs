//! The one place that sets and reads the number of threads. [`init`] sizes rayon's global pool
//! (every parallel loop in fmcore) and faer's global parallelism (its GEMMs, factorisations and
//! solves) together; the tools call it once, from `--threads N`, before any work. Code in
//! fmcore asks [`par`] for faer's setting and [`count`] for the pool size, never the crates.
//!
//! Results do not depend on the count: every parallel reduction splits its work by sizes, not
//! by threads (the golden tests compare 1 and 2 threads).

use faer::Par;

/// Use `n` threads (0 = all cores). The calling thread becomes worker 0 of the pool, so a join
/// or parallel loop started by a tool runs its first half in place instead of handing all of it
/// to a sleeping worker and blocking (that handoff cost fm-eigs 35 % of its Gram-Schmidt time
/// with one thread). Later calls do not resize rayon's pool (it is built once per process).
pub fn init(n: usize) -> usize {
    let n = if n == 0 { std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1) } else { n };
    let _ = rayon::ThreadPoolBuilder::new().num_threads(n).use_current_thread().build_global();
    faer::set_global_parallelism(if n > 1 { Par::rayon(n) } else { Par::Seq });
    n
}

/// faer's parallelism for large products and factorisations.
pub fn par() -> Par {
    faer::get_global_parallelism()
}

/// Threads in rayon's pool.
pub fn count() -> usize {
    rayon::current_num_threads()
}
