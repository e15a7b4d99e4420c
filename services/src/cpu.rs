//! CPU time used by this process or by its reaped children (`getrusage`), for reports and
//! benchmarks. Figures, not clocks: nothing here feeds a process's timing.

use serde::Deserialize;

/// User and system CPU time, s.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CpuTime {
    /// User time, s.
    pub user_s: f64,
    /// System (kernel) time, s.
    pub system_s: f64,
}

impl CpuTime {
    /// User plus system, s.
    pub fn total_s(&self) -> f64 {
        self.user_s + self.system_s
    }

    /// The total of a `cpu` object of a report (as written from a [`CpuTime`]), if it is one.
    pub fn total_in(v: &serde_json::Value) -> Option<f64> {
        CpuTime::deserialize(v).ok().map(|c| c.total_s())
    }
}

fn usage(who: libc::c_int) -> CpuTime {
    // SAFETY: `getrusage` writes one `rusage` into the zeroed struct it is given and
    // reads nothing else; `who` is one of the two constants below.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::getrusage(who, &mut u) };
    if rc != 0 {
        return CpuTime::default();
    }
    let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    CpuTime {
        user_s: s(u.ru_utime),
        system_s: s(u.ru_stime),
    }
}

/// CPU time of this process so far (every thread).
pub fn this_process() -> CpuTime {
    usage(libc::RUSAGE_SELF)
}

/// CPU time of this process's children that have been waited for.
pub fn reaped_children() -> CpuTime {
    usage(libc::RUSAGE_CHILDREN)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn own_cpu_time_grows_with_work() {
        let a = this_process();
        let mut x = 0u64;
        for i in 0..20_000_000u64 {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(i));
        }
        std::hint::black_box(x);
        let b = this_process();
        assert!(b.total_s() > a.total_s(), "{a:?} -> {b:?}");
        assert!(b.user_s - a.user_s > 0.0);
    }
}
