//! Where a user's runs keep their iceoryx2 files, and run ids nobody else can guess.
//!
//! iceoryx2's own files (node and service descriptions, event sockets) live in a directory
//! of the user's own, mode 0700: `$ROP_IOX_ROOT` if set, else `/dev/shm/rop-<uid>/` where
//! `/dev/shm` is a directory (memory-backed: creating, listing and removing them costs no
//! journal, so every process's start-up and the recorder's service discovery are several
//! times faster than on a disk-backed `/tmp`), else `$TMPDIR/rop-<uid>/`. The directory is
//! made 0700 if missing; if it exists it must be a directory (not a link) owned by this
//! user with no access for group or others, or every run refuses to start and says why: in
//! a world-writable `/dev/shm`, another local user could otherwise pre-create or watch a
//! run's files. The shared-memory segments themselves are POSIX objects named by the run's
//! prefix; [`fresh_run_id`] makes that prefix unguessable, so nobody can squat it.

use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// The directory of the user's iceoryx2 files (see the module docs), made and checked once
/// per process: every process of a run takes it from here, so they agree (a process
/// started with another `ROP_IOX_ROOT` sees none of a run's services). Ends with `/`.
pub fn iox_root() -> Result<String, String> {
    static ROOT: std::sync::OnceLock<Result<String, String>> = std::sync::OnceLock::new();
    ROOT.get_or_init(|| {
        let dir = default_dir();
        ensure_private_dir(&dir)?;
        let mut s = dir.to_string_lossy().into_owned();
        if !s.ends_with('/') {
            s.push('/');
        }
        Ok(s)
    })
    .clone()
}

fn euid() -> u32 {
    rustix::process::geteuid().as_raw()
}

fn default_dir() -> PathBuf {
    if let Some(r) = std::env::var_os("ROP_IOX_ROOT") {
        return PathBuf::from(r);
    }
    let user = format!("rop-{}", euid());
    let shm = Path::new("/dev/shm");
    if shm.is_dir() {
        shm.join(user)
    } else {
        std::env::temp_dir().join(user)
    }
}

/// Makes `dir` (mode 0700) if it is missing, then checks that it is a directory, not a
/// link, owned by this user, with no permission for group or others. The error names the
/// directory and what is wrong with it.
pub fn ensure_private_dir(dir: &Path) -> Result<(), String> {
    let shown = dir.display();
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => {
            return Err(format!(
                "cannot create the directory {shown} for rop's runs: {e}"
            ));
        }
    }
    let m = std::fs::symlink_metadata(dir)
        .map_err(|e| format!("cannot read the directory {shown} for rop's runs: {e}"))?;
    if m.file_type().is_symlink() {
        return Err(format!(
            "{shown} is a symbolic link, not a directory: refusing to keep rop's runs there"
        ));
    }
    if !m.is_dir() {
        return Err(format!(
            "{shown} is not a directory: cannot keep rop's runs there"
        ));
    }
    let me = euid();
    if m.uid() != me {
        return Err(format!(
            "{shown} belongs to user {}, not to this user ({me}): refusing to keep rop's runs \
             there (remove it, or set ROP_IOX_ROOT to a directory of your own)",
            m.uid()
        ));
    }
    let mode = m.permissions().mode() & 0o777;
    if mode & 0o077 != 0 {
        return Err(format!(
            "{shown} has mode {mode:03o}: group or others may use it; refusing to keep rop's \
             runs there (chmod 700 it, or set ROP_IOX_ROOT to a private directory)"
        ));
    }
    Ok(())
}

/// A run id nobody else can guess: `run-` and 64 random bits from the kernel, in hex.
pub fn fresh_run_id() -> Result<String, String> {
    let mut b = [0u8; 8];
    let mut filled = 0;
    while filled < b.len() {
        match rustix::rand::getrandom(&mut b[filled..], rustix::rand::GetRandomFlags::empty()) {
            Ok(n) => filled += n,
            Err(rustix::io::Errno::INTR) => {}
            Err(e) => return Err(format!("cannot read random bytes for a run id: {e}")),
        }
    }
    Ok(format!("run-{:016x}", u64::from_le_bytes(b)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("rop-root-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_missing_directory_is_made_private_and_an_open_one_is_refused() {
        let d = scratch("mode");
        ensure_private_dir(&d).expect("made");
        let mode = std::fs::metadata(&d).expect("meta").permissions().mode() & 0o777;
        assert_eq!(mode, 0o700);
        ensure_private_dir(&d).expect("ours, private: accepted again");
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o755)).expect("chmod");
        let e = ensure_private_dir(&d).expect_err("group and others may read it");
        assert!(
            e.contains("has mode 755") && e.contains(&d.display().to_string()),
            "{e}"
        );
        std::fs::remove_dir(&d).expect("cleanup");
    }

    #[test]
    fn a_link_or_a_file_is_refused() {
        let d = scratch("link");
        let target = scratch("link-target");
        std::fs::create_dir(&target).expect("target");
        std::os::unix::fs::symlink(&target, &d).expect("link");
        let e = ensure_private_dir(&d).expect_err("a link");
        assert!(e.contains("symbolic link"), "{e}");
        std::fs::remove_file(&d).expect("cleanup");
        std::fs::write(&d, b"x").expect("file");
        let e = ensure_private_dir(&d).expect_err("a file");
        assert!(e.contains("not a directory"), "{e}");
        std::fs::remove_file(&d).expect("cleanup");
        std::fs::remove_dir(&target).expect("cleanup");
    }

    #[test]
    fn a_directory_of_another_user_is_refused() {
        let d = scratch("owner");
        ensure_private_dir(&d).expect("made");
        rustix::fs::chown(&d, Some(rustix::process::Uid::from_raw(4321)), None)
            .expect("chown to another user (this test runs as root, as CI does)");
        let e = ensure_private_dir(&d).expect_err("someone else's");
        assert!(e.contains("belongs to user 4321"), "{e}");
        std::fs::remove_dir(&d).expect("cleanup");
    }

    #[test]
    fn fresh_run_ids_are_valid_and_differ() {
        let a = fresh_run_id().expect("id");
        let b = fresh_run_id().expect("id");
        assert_ne!(a, b);
        assert_eq!(a.len(), "run-".len() + 16);
        crate::bus::RunId::new(&a).expect("a valid run id");
    }
}
