//! CPU time used by this process, by its reaped children (`getrusage`), or by one child as
//! it is reaped (`wait4`), for reports and benchmarks. Figures, not clocks: nothing here
//! feeds a process's timing.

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
    // SAFETY: `rusage` is plain integers, for which all-zero bytes are a valid value.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `getrusage` writes one `rusage` into the struct it is given and reads nothing
    // else; `who` is one of the two constants below.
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

/// A child process whose own CPU time is taken when it is reaped: `RUSAGE_CHILDREN` holds
/// every child ever waited for by this process and by the process it replaced (`cargo run`
/// `exec`s its build, so its compilers' time would be counted), while `wait4` gives one
/// child's usage alone (its own and its waited-for descendants').
#[derive(Debug)]
pub struct Reaped {
    child: std::process::Child,
    done: Option<(std::process::ExitStatus, CpuTime)>,
}

impl Reaped {
    /// Takes over a spawned child; from now on it is waited for only through this.
    pub fn new(child: std::process::Child) -> Self {
        Self { child, done: None }
    }

    /// The child's pid.
    pub fn id(&self) -> u32 {
        self.child.id()
    }

    /// Its exit status and CPU time if it has ended (reaping it then), else `None`.
    ///
    /// # Errors
    /// `wait4` failed (not for a child that has merely not ended).
    pub fn try_wait(&mut self) -> std::io::Result<Option<std::process::ExitStatus>> {
        self.wait4(libc::WNOHANG)
    }

    /// Waits for it to end.
    ///
    /// # Errors
    /// `wait4` failed.
    pub fn wait(&mut self) -> std::io::Result<std::process::ExitStatus> {
        loop {
            if let Some(st) = self.wait4(0)? {
                return Ok(st);
            }
        }
    }

    /// Sends SIGKILL unless it has been reaped already (its pid may then be another's).
    pub fn kill(&mut self) {
        if self.done.is_none() {
            let _ = self.child.kill();
        }
    }

    /// Sends SIGTERM unless it has ended.
    pub fn terminate(&mut self) {
        if matches!(self.try_wait(), Ok(None))
            && let Ok(pid) = i32::try_from(self.child.id())
        {
            // SAFETY: `kill` takes two integers and touches no memory; the child has not
            // been reaped (just checked), so the pid is still this child's.
            unsafe { libc::kill(pid, libc::SIGTERM) };
        }
    }

    /// The CPU time the child used, once it has been reaped.
    pub fn cpu(&self) -> Option<CpuTime> {
        self.done.map(|(_, c)| c)
    }

    fn wait4(&mut self, options: libc::c_int) -> std::io::Result<Option<std::process::ExitStatus>> {
        use std::os::unix::process::ExitStatusExt as _;
        if let Some((st, _)) = self.done {
            return Ok(Some(st));
        }
        let pid = i32::try_from(self.child.id())
            .map_err(|_| std::io::Error::other("pid out of range"))?;
        let mut status: libc::c_int = 0;
        // SAFETY: `rusage` is plain integers, for which all-zero bytes are a valid value.
        let mut u: libc::rusage = unsafe { std::mem::zeroed() };
        let rc = loop {
            // SAFETY: `wait4` writes one status and one `rusage` into the locals it is
            // given and reads nothing else.
            let rc = unsafe { libc::wait4(pid, &mut status, options, &mut u) };
            if rc == -1 && std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted
            {
                continue;
            }
            break rc;
        };
        match rc {
            -1 => Err(std::io::Error::last_os_error()),
            0 => Ok(None),
            _ => {
                let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
                let st = std::process::ExitStatus::from_raw(status);
                self.done = Some((
                    st,
                    CpuTime {
                        user_s: s(u.ru_utime),
                        system_s: s(u.ru_stime),
                    },
                ));
                Ok(Some(st))
            }
        }
    }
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

    #[test]
    fn a_reaped_child_counts_its_own_time_only() {
        // A busy child reaped the usual way: it counts in RUSAGE_CHILDREN.
        let busy = std::process::Command::new("sh")
            .args(["-c", "i=0; while [ $i -lt 300000 ]; do i=$((i+1)); done"])
            .status()
            .expect("sh");
        assert!(busy.success());
        let all = reaped_children();
        assert!(all.total_s() > 0.05, "{all:?}");
        // An idle one reaped through `Reaped`: its own time, not the busy one's.
        let mut idle = Reaped::new(std::process::Command::new("true").spawn().expect("true"));
        assert!(idle.cpu().is_none());
        let st = idle.wait().expect("wait");
        assert!(st.success());
        assert_eq!(
            idle.try_wait().expect("again"),
            Some(st),
            "kept once reaped"
        );
        let own = idle.cpu().expect("reaped");
        assert!(own.total_s() < all.total_s() / 2.0, "{own:?} vs {all:?}");
        // A failing child's status comes through.
        let mut bad = Reaped::new(
            std::process::Command::new("sh")
                .args(["-c", "exit 3"])
                .spawn()
                .expect("sh"),
        );
        assert_eq!(bad.wait().expect("wait").code(), Some(3));
    }
}
