//! The supervisor's pause between two looks at its children: it ends as soon as one of
//! them exits (through a pidfd per child), else after the timeout. A fixed sleep would
//! add up to its whole length to every run's end, after the last process has exited.

use std::process::Child;
use std::time::Duration;

/// Sleeps until one of `children` has exited (it is then ready to be reaped with
/// `try_wait`) or `timeout` has passed. Where pidfds are unavailable (Linux before 5.3),
/// it sleeps the whole timeout.
pub fn until_one_exits<'a>(children: impl IntoIterator<Item = &'a Child>, timeout: Duration) {
    let mut fds: Vec<libc::pollfd> = Vec::new();
    for child in children {
        // SAFETY: pidfd_open takes a pid and flags and returns a new descriptor or -1. The
        // pid is a child that has not been reaped yet, so it cannot name another process.
        let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, child.id() as libc::pid_t, 0) };
        if fd < 0 {
            close_all(&fds);
            std::thread::sleep(timeout);
            return;
        }
        fds.push(libc::pollfd {
            fd: fd as libc::c_int,
            events: libc::POLLIN,
            revents: 0,
        });
    }
    let ms = timeout.as_millis().min(i32::MAX as u128) as libc::c_int;
    // SAFETY: `fds` is a valid array of `fds.len()` pollfd entries. An interrupted or
    // failed poll only shortens the pause; the caller looks at every child either way.
    unsafe {
        libc::poll(fds.as_mut_ptr(), fds.len() as libc::nfds_t, ms);
    }
    close_all(&fds);
}

fn close_all(fds: &[libc::pollfd]) {
    for p in fds {
        // SAFETY: each descriptor was opened above and is closed once.
        unsafe {
            libc::close(p.fd);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::Command;
    use std::time::Instant;

    #[test]
    fn returns_when_a_child_exits_not_at_the_timeout() {
        let mut quick = Command::new("true").spawn().unwrap();
        let mut slow = Command::new("sleep").arg("30").spawn().unwrap();
        let start = Instant::now();
        until_one_exits([&quick, &slow], Duration::from_secs(20));
        // The 20 s timeout was not waited out: `true` ended and woke the pause.
        assert!(start.elapsed() < Duration::from_secs(10));
        assert!(quick.try_wait().unwrap().is_some());
        slow.kill().unwrap();
        slow.wait().unwrap();
    }

    #[test]
    fn without_an_exit_it_waits_the_timeout() {
        let mut slow = Command::new("sleep").arg("30").spawn().unwrap();
        let start = Instant::now();
        until_one_exits([&slow], Duration::from_millis(200));
        assert!(start.elapsed() >= Duration::from_millis(200));
        assert!(slow.try_wait().unwrap().is_none());
        slow.kill().unwrap();
        slow.wait().unwrap();
    }
}
