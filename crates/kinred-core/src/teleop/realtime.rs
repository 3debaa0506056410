//! Real-time scheduling and locked memory for a UDP end (issue 18), opt-in: the end's thread
//! under `SCHED_FIFO` and the process's memory locked (`mlockall`), while the end runs.
//!
//! Under the default scheduler a 1 kHz thread that sleeps to its deadline wakes when the kernel
//! gets round to it: the timer slack (50 µs for a normal thread) and whatever else runs on the
//! core add to every tick, and a busy neighbour can hold the core for milliseconds. A
//! `SCHED_FIFO` thread preempts every normal one the moment its timer fires and has no timer
//! slack; locked memory means no tick waits for a page to be faulted in (or swapped back).
//!
//! - **Permission.** Both need privileges on Linux: `SCHED_FIFO` needs `CAP_SYS_NICE` or an
//!   `RLIMIT_RTPRIO` (`ulimit -r`) at least the priority asked for; `mlockall` needs
//!   `CAP_IPC_LOCK` or an `RLIMIT_MEMLOCK` (`ulimit -l`) larger than the process. Root has
//!   both (a container's root may not). [`RealtimeMode::Try`] goes on without what was refused,
//!   each refusal one line saying what failed, why and how to permit it (kept in
//!   [`RealtimeState::refused`]); [`RealtimeMode::Require`] fails with that line instead.
//! - **Scope.** The policy is set for the calling thread (the one that runs the end) and put
//!   back when the [`Realtime`] guard drops. Locking is process-wide: two ends in one process
//!   share it, and the memory is unlocked when the last of them ends.
//! - **Cost.** A FIFO thread that never slept would starve the normal threads of its core (the
//!   kernel's real-time throttling leaves them 5 % of each second); an end sleeps most of each
//!   period, unless it also busy-waits ([`super::udp::EndConfig::spin_us`]). Locking pins every
//!   page the process maps, from now on, in RAM.
//! - **Elsewhere.** Other systems get the Linux-only line (a refusal under `Try`).
//!
//! This is the one module of the core that calls the C library: the four calls are `unsafe`
//! only as foreign functions; each takes plain values or a pointer to a local.
#![allow(unsafe_code)]

use std::sync::Mutex;

use crate::{Error, Result};

/// Whether an end asks for real-time scheduling and locked memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RealtimeMode {
    /// The default scheduler, memory unlocked.
    #[default]
    Off,
    /// Ask; go on without what is refused (each refusal one line in the report).
    Try,
    /// Ask; fail with one line if anything is refused.
    Require,
}

/// The mode and the `SCHED_FIFO` priority (1–99; higher preempts lower).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RealtimeConfig {
    pub mode: RealtimeMode,
    pub priority: i32,
}

impl Default for RealtimeConfig {
    fn default() -> Self {
        RealtimeConfig { mode: RealtimeMode::Off, priority: Self::DEFAULT_PRIORITY }
    }
}

impl RealtimeConfig {
    /// Above the kernel's interrupt threads (50) would starve the network interrupts the end
    /// waits for; 40 is above every normal thread and below them.
    pub const DEFAULT_PRIORITY: i32 = 40;
}

/// What was actually in effect while the end ran.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RealtimeState {
    /// The mode asked for.
    pub mode: RealtimeMode,
    /// The `SCHED_FIFO` priority the end's thread ran at, None under the default scheduler.
    pub fifo_priority: Option<i32>,
    /// The process's memory was locked.
    pub memory_locked: bool,
    /// One line per refusal: what failed, why, how to permit it.
    pub refused: Vec<String>,
}

/// Ends in this process holding the memory lock.
static LOCKED_BY: Mutex<usize> = Mutex::new(0);

/// In effect from [`Realtime::enter`] until it drops (on the thread that entered).
#[derive(Debug)]
pub struct Realtime {
    state: RealtimeState,
    #[cfg(target_os = "linux")]
    previous: Option<(libc::c_int, libc::sched_param)>,
}

impl Realtime {
    /// Asks for what `cfg` says on the calling thread; under `Require`, any refusal is an error
    /// (and whatever was granted is put back).
    pub fn enter(cfg: &RealtimeConfig) -> Result<Realtime> {
        if !(1..=99).contains(&cfg.priority) {
            return Err(Error::config("realtime_priority", format!("must be in [1, 99], got {}", cfg.priority)));
        }
        let mut rt = Realtime {
            state: RealtimeState { mode: cfg.mode, ..RealtimeState::default() },
            #[cfg(target_os = "linux")]
            previous: None,
        };
        if cfg.mode == RealtimeMode::Off {
            return Ok(rt);
        }
        rt.ask(cfg.priority);
        if cfg.mode == RealtimeMode::Require && !rt.state.refused.is_empty() {
            return Err(Error::config("realtime", rt.state.refused.join("; ")));
        }
        Ok(rt)
    }

    pub fn state(&self) -> &RealtimeState {
        &self.state
    }

    #[cfg(not(target_os = "linux"))]
    fn ask(&mut self, _priority: i32) {
        self.state.refused.push(format!(
            "real-time scheduling and memory locking are implemented on Linux only (this is {})",
            std::env::consts::OS
        ));
    }

    #[cfg(target_os = "linux")]
    fn ask(&mut self, priority: i32) {
        let me = unsafe { libc::pthread_self() };
        let mut policy = 0;
        let mut param = libc::sched_param { sched_priority: 0 };
        if unsafe { libc::pthread_getschedparam(me, &mut policy, &mut param) } == 0 {
            let fifo = libc::sched_param { sched_priority: priority };
            match unsafe { libc::pthread_setschedparam(me, libc::SCHED_FIFO, &fifo) } {
                0 => {
                    self.previous = Some((policy, param));
                    self.state.fifo_priority = Some(priority);
                }
                errno => self.state.refused.push(fifo_refusal(priority, errno)),
            }
        }
        let mut n = LOCKED_BY.lock().unwrap_or_else(|e| e.into_inner());
        if *n == 0 && unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
            self.state.refused.push(lock_refusal(std::io::Error::last_os_error()));
            return;
        }
        *n += 1;
        self.state.memory_locked = true;
    }
}

impl Drop for Realtime {
    fn drop(&mut self) {
        #[cfg(target_os = "linux")]
        {
            if let Some((policy, param)) = self.previous.take() {
                unsafe { libc::pthread_setschedparam(libc::pthread_self(), policy, &param) };
            }
            if self.state.memory_locked {
                let mut n = LOCKED_BY.lock().unwrap_or_else(|e| e.into_inner());
                *n -= 1;
                if *n == 0 {
                    unsafe { libc::munlockall() };
                }
            }
        }
    }
}

/// A line of `/proc/self/status`'s `CapEff` bit `bit` (None if unreadable).
#[cfg(target_os = "linux")]
fn has_capability(bit: u32) -> Option<bool> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let hex = status.lines().find_map(|l| l.strip_prefix("CapEff:"))?.trim();
    Some(u64::from_str_radix(hex, 16).ok()? >> bit & 1 == 1)
}

#[cfg(target_os = "linux")]
fn soft_limit(resource: libc::__rlimit_resource_t) -> Option<u64> {
    let mut r = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    (unsafe { libc::getrlimit(resource, &mut r) } == 0).then_some(r.rlim_cur)
}

#[cfg(target_os = "linux")]
fn limit_text(v: Option<u64>, unit: u64, suffix: &str) -> String {
    match v {
        Some(libc::RLIM_INFINITY) => "unlimited".into(),
        Some(v) => format!("{}{suffix}", v / unit),
        None => "unknown".into(),
    }
}

const CAP_IPC_LOCK: u32 = 14;
const CAP_SYS_NICE: u32 = 23;

#[cfg(target_os = "linux")]
fn cap_text(bit: u32) -> &'static str {
    match has_capability(bit) {
        Some(true) => "present",
        Some(false) => "missing",
        None => "unknown",
    }
}

#[cfg(target_os = "linux")]
fn fifo_refusal(priority: i32, errno: i32) -> String {
    let e = std::io::Error::from_raw_os_error(errno);
    format!(
        "SCHED_FIFO priority {priority} refused ({e}): it needs CAP_SYS_NICE ({}) or RLIMIT_RTPRIO >= {priority} \
         (ulimit -r is {}); run as root, `setcap cap_sys_nice+ep` the interpreter, or raise `ulimit -r`",
        cap_text(CAP_SYS_NICE),
        limit_text(soft_limit(libc::RLIMIT_RTPRIO), 1, ""),
    )
}

#[cfg(target_os = "linux")]
fn lock_refusal(e: std::io::Error) -> String {
    format!(
        "mlockall refused ({e}): it needs CAP_IPC_LOCK ({}) or RLIMIT_MEMLOCK above the process's size \
         (ulimit -l is {}); run as root, `setcap cap_ipc_lock+ep` the interpreter, or raise `ulimit -l`",
        cap_text(CAP_IPC_LOCK),
        limit_text(soft_limit(libc::RLIMIT_MEMLOCK), 1024, " KiB"),
    )
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;

    fn policy() -> (i32, i32) {
        let mut policy = 0;
        let mut param = libc::sched_param { sched_priority: 0 };
        assert_eq!(unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) }, 0);
        (policy, param.sched_priority)
    }

    fn vm_locked_kib() -> u64 {
        let status = std::fs::read_to_string("/proc/self/status").unwrap();
        let line = status.lines().find_map(|l| l.strip_prefix("VmLck:")).unwrap();
        line.trim().trim_end_matches("kB").trim().parse().unwrap()
    }

    #[test]
    fn off_changes_nothing_and_bad_priority_is_refused() {
        let before = policy();
        let rt = Realtime::enter(&RealtimeConfig::default()).unwrap();
        assert_eq!(rt.state(), &RealtimeState::default());
        assert_eq!(policy(), before);
        for p in [0, 100, -1] {
            let err = Realtime::enter(&RealtimeConfig { mode: RealtimeMode::Try, priority: p }).unwrap_err();
            assert!(err.to_string().contains("realtime_priority"), "{err}");
        }
    }

    /// What the kernel reports for this thread, against what the guard says: granted where
    /// permitted (root here), refused with the reason otherwise; put back on drop.
    #[test]
    fn try_reports_what_the_kernel_granted_and_puts_it_back() {
        // Run in its own thread so the test harness's other threads keep their policy.
        std::thread::spawn(|| {
            let before = policy();
            let cfg = RealtimeConfig { mode: RealtimeMode::Try, priority: 7 };
            let rt = Realtime::enter(&cfg).unwrap();
            let s = rt.state().clone();
            if s.fifo_priority.is_some() {
                assert_eq!(policy(), (libc::SCHED_FIFO, 7));
            } else {
                assert_eq!(policy(), before);
                assert!(s.refused.iter().any(|l| l.starts_with("SCHED_FIFO priority 7 refused")), "{s:?}");
            }
            if s.memory_locked {
                assert!(vm_locked_kib() > 0);
            } else {
                assert!(s.refused.iter().any(|l| l.starts_with("mlockall refused")), "{s:?}");
            }
            assert_eq!(s.refused.len(), s.fifo_priority.is_none() as usize + !s.memory_locked as usize);
            drop(rt);
            assert_eq!(policy(), before);
        })
        .join()
        .unwrap();
    }

    const CHILD: &str = "KINRED_REALTIME_REFUSED_CHILD";

    /// The refused path, for real: this test binary again, in a child without CAP_SYS_NICE and
    /// CAP_IPC_LOCK (dropped from its bounding set by util-linux's `setpriv` when we are root)
    /// and with RLIMIT_RTPRIO 0 and RLIMIT_MEMLOCK 64 KiB (set in the child before it asks).
    #[test]
    fn refused_without_the_capabilities_says_why() {
        if std::env::var_os(CHILD).is_some() {
            for (resource, v) in [(libc::RLIMIT_RTPRIO, 0), (libc::RLIMIT_MEMLOCK, 64 << 10)] {
                let r = libc::rlimit { rlim_cur: v, rlim_max: v };
                assert_eq!(unsafe { libc::setrlimit(resource, &r) }, 0);
            }
            assert_eq!((has_capability(CAP_SYS_NICE), has_capability(CAP_IPC_LOCK)), (Some(false), Some(false)));
            let before = policy();
            let rt = Realtime::enter(&RealtimeConfig { mode: RealtimeMode::Try, priority: 30 }).unwrap();
            let s = rt.state();
            assert_eq!((s.fifo_priority, s.memory_locked), (None, false));
            assert_eq!(s.refused.len(), 2, "{s:?}");
            assert!(s.refused[0].starts_with("SCHED_FIFO priority 30 refused (Operation not permitted"), "{s:?}");
            assert!(s.refused[0].contains("CAP_SYS_NICE (missing)") && s.refused[0].contains("ulimit -r is 0"));
            assert!(s.refused[1].starts_with("mlockall refused ("), "{s:?}");
            assert!(s.refused[1].contains("CAP_IPC_LOCK (missing)") && s.refused[1].contains("ulimit -l is 64 KiB"));
            assert!(s.refused.iter().all(|l| !l.contains('\n')));
            assert_eq!(policy(), before);
            drop(rt);
            let err = Realtime::enter(&RealtimeConfig { mode: RealtimeMode::Require, priority: 30 }).unwrap_err();
            let text = err.to_string();
            assert!(text.starts_with("invalid realtime: SCHED_FIFO priority 30 refused") && !text.contains('\n'));
            assert!(text.contains("; mlockall refused"), "{text}");
            assert_eq!(policy(), before);
            println!("the refused path was checked");
            return;
        }
        let me = std::env::current_exe().unwrap();
        let test = "teleop::realtime::tests::refused_without_the_capabilities_says_why";
        let mut cmd = if unsafe { libc::geteuid() } == 0 {
            let mut c = std::process::Command::new("setpriv");
            c.args(["--bounding-set", "-sys_nice,-ipc_lock"]).arg(&me);
            c
        } else {
            std::process::Command::new(&me)
        };
        let out = cmd
            .args(["--exact", test, "--nocapture", "--test-threads=1"])
            .env(CHILD, "1")
            .output()
            .expect("setpriv (util-linux) runs the child without the capabilities");
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
        assert!(stdout.contains("the refused path was checked"), "{stdout}");
    }
}
