//! Measuring helpers shared by the benches, `plan` and the tools: CPU time, medians, percentages,
//! cloud distances.

/// CPU seconds used so far by `who` (`libc::RUSAGE_THREAD`, `RUSAGE_SELF` or `RUSAGE_CHILDREN`).
pub fn cpu_seconds(who: i32) -> f64 {
    // SAFETY: getrusage only writes the struct we hand it.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(who, &mut u) };
    let t = |tv: libc::timeval| tv.tv_sec as f64 + tv.tv_usec as f64 * 1e-6;
    t(u.ru_utime) + t(u.ru_stime)
}

/// CPU seconds this thread has used, to the nanosecond (`CLOCK_THREAD_CPUTIME_ID`; the
/// rusage counters advance in scheduler ticks, 4 ms here, too coarse for one refinement).
pub fn thread_cpu_seconds() -> f64 {
    // SAFETY: clock_gettime only writes the struct we hand it.
    let mut t: libc::timespec = unsafe { std::mem::zeroed() };
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) };
    t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
}

/// The median (upper middle for an even count; NaN when empty).
pub fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Whole-number counts (`usize`, `u64`, `u32`) as the tools and benches keep them.
pub trait Count: Copy {
    fn as_f64(self) -> f64;
}
impl Count for usize {
    fn as_f64(self) -> f64 {
        self as f64
    }
}
impl Count for u64 {
    fn as_f64(self) -> f64 {
        self as f64
    }
}
impl Count for u32 {
    fn as_f64(self) -> f64 {
        f64::from(self)
    }
}

/// `part` as a percentage of `whole`; 0 when there is nothing to count.
pub fn percent(part: impl Count, whole: impl Count) -> f64 {
    let whole = whole.as_f64();
    if whole == 0.0 {
        0.0
    } else {
        100.0 * part.as_f64() / whole
    }
}

/// A one-thread pool, so CPU time measured around it is one core's work.
pub fn one_thread_pool() -> anyhow::Result<rayon::ThreadPool> {
    Ok(rayon::ThreadPoolBuilder::new().num_threads(1).build()?)
}

/// Distance between two points of a label cloud.
pub fn distance(a: &[f32; 3], b: &[f32; 3]) -> f64 {
    (0..3).map(|k| (a[k] as f64 - b[k] as f64).powi(2)).sum::<f64>().sqrt()
}

/// Mean and 95th percentile (NaN when empty); sorts `v`.
pub fn mean_and_p95(v: &mut [f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    v.sort_by(f64::total_cmp);
    (v.iter().sum::<f64>() / v.len() as f64, v[(v.len() * 95 / 100).min(v.len() - 1)])
}

/// Splits `seconds` measured over a probe's settles and examples in proportion to their work
/// (vertex- or particle-steps), so a caller can scale each to the recipe's counts.
pub fn split_by_work(seconds: f64, settle_work: u64, example_work: u64) -> (f64, f64) {
    let total = (settle_work + example_work).max(1) as f64;
    (seconds * settle_work as f64 / total, seconds * example_work as f64 / total)
}
