//! Has a run's set of services changed? One cheap answer for the recorder's re-discovery.
//!
//! iceoryx2 keeps one static config file per service in its service directory (shared by
//! every run on the machine). It creates the file under its final name, writable, fills it,
//! then makes it read-only: a listing made in between does not see the service yet. So a
//! change is any creation, removal or attribute change of a file whose name starts with the
//! run's prefix. A full listing costs about 10 ms (iceoryx2 reads every node's details of
//! every service), so the recorder lists only when this says so.
//!
//! On Linux the directory is watched with inotify: a check is one non-blocking `read`.
//! Where inotify cannot be had (no directory yet, a watch limit reached), a check reads the
//! directory and compares the run's file names and modes with the last mark. Both err on the
//! side of "changed".

use std::os::fd::OwnedFd;
use std::path::{Path, PathBuf};

use rustix::fs::inotify;
use rustix::io::Errno;

/// Watches the run's files in a service directory; see the module docs.
#[derive(Debug)]
pub struct ServiceWatch {
    dir: PathBuf,
    prefix: String,
    /// The inotify instance, once its watch on `dir` is in place.
    inotify: Option<OwnedFd>,
    /// A change was seen since the last [`Self::mark`].
    dirty: bool,
    /// Without inotify: the run's files at the last mark.
    stamp: Option<Stamp>,
    /// False: never use inotify (read the directory at every check).
    allow_inotify: bool,
}

/// The run's files in the directory: count and an order-independent hash of names and modes.
type Stamp = (u64, u64);

impl ServiceWatch {
    /// Watches `dir` for files named `prefix*`. Starts dirty (nothing was listed yet).
    pub fn new(dir: &Path, prefix: &str) -> Self {
        Self::with(dir, prefix, true)
    }

    /// Watches the service directory of the run whose iceoryx2 config is `config`.
    pub fn of_run(config: &iceoryx2::config::Config) -> Self {
        Self::new(
            Path::new(&config.global.service_dir().to_string()),
            &config.global.prefix.to_string(),
        )
    }

    fn with(dir: &Path, prefix: &str, allow_inotify: bool) -> Self {
        let mut w = Self {
            dir: dir.to_owned(),
            prefix: prefix.to_owned(),
            inotify: None,
            dirty: true,
            stamp: None,
            allow_inotify,
        };
        w.try_watch();
        w
    }

    /// Whether changes are seen through inotify (else by reading the directory).
    pub fn uses_inotify(&self) -> bool {
        self.inotify.is_some()
    }

    fn try_watch(&mut self) {
        if self.inotify.is_some() || !self.allow_inotify {
            return;
        }
        let Ok(fd) = inotify::init(inotify::CreateFlags::NONBLOCK | inotify::CreateFlags::CLOEXEC)
        else {
            return;
        };
        let flags = inotify::WatchFlags::CREATE
            | inotify::WatchFlags::DELETE
            | inotify::WatchFlags::ATTRIB
            | inotify::WatchFlags::MOVED_TO
            | inotify::WatchFlags::MOVED_FROM
            | inotify::WatchFlags::CLOSE_WRITE
            | inotify::WatchFlags::DELETE_SELF
            | inotify::WatchFlags::MOVE_SELF;
        if inotify::add_watch(&fd, &self.dir, flags).is_ok() {
            // Whatever happened before the watch is unknown: changed.
            self.dirty = true;
            self.inotify = Some(fd);
        }
    }

    /// Reads the queued events; true if one of them concerns the run (or the queue
    /// overflowed, or the watch is gone, or reading failed).
    fn drain(&mut self) -> bool {
        let Some(fd) = self.inotify.as_ref() else {
            return true;
        };
        let mut buf = [std::mem::MaybeUninit::<u8>::uninit(); 4096];
        let mut reader = inotify::Reader::new(fd, &mut buf);
        let mut seen = false;
        let mut lost = false;
        loop {
            match reader.next() {
                Ok(e) => {
                    let f = e.events();
                    if f.intersects(
                        inotify::ReadFlags::QUEUE_OVERFLOW
                            | inotify::ReadFlags::IGNORED
                            | inotify::ReadFlags::DELETE_SELF
                            | inotify::ReadFlags::MOVE_SELF,
                    ) {
                        seen = true;
                        lost |= !f.contains(inotify::ReadFlags::QUEUE_OVERFLOW);
                    } else if e
                        .file_name()
                        .is_some_and(|n| n.to_bytes().starts_with(self.prefix.as_bytes()))
                    {
                        seen = true;
                    }
                }
                Err(Errno::AGAIN) => break,
                Err(Errno::INTR) => continue,
                Err(_) => {
                    seen = true;
                    lost = true;
                    break;
                }
            }
        }
        if lost {
            // The directory was removed or moved, or reading failed: watch it anew.
            self.inotify = None;
        }
        seen
    }

    /// Whether the run's files changed since the last [`Self::mark`].
    pub fn changed(&mut self) -> bool {
        self.try_watch();
        if self.inotify.is_some() {
            if self.drain() {
                self.dirty = true;
            }
            return self.dirty;
        }
        self.dirty || self.stamp.is_none() || self.stamp != stamp(&self.dir, &self.prefix)
    }

    /// Makes the next [`Self::changed`] say yes (a listing found something not ready yet).
    pub fn touch(&mut self) {
        self.dirty = true;
    }

    /// Takes the current state as seen: call it right before listing the services, so a
    /// change made while listing shows at the next [`Self::changed`].
    pub fn mark(&mut self) {
        self.try_watch();
        if self.inotify.is_some() {
            self.drain();
            self.stamp = None;
        } else {
            self.stamp = stamp(&self.dir, &self.prefix);
        }
        self.dirty = false;
    }
}

/// The number of the run's files (names starting with `prefix`) in `dir` and an
/// order-independent hash of their names and modes, if the directory can be read.
fn stamp(dir: &Path, prefix: &str) -> Option<Stamp> {
    use std::os::unix::fs::PermissionsExt;
    let (mut n, mut sum) = (0u64, 0u64);
    for e in std::fs::read_dir(dir).ok()? {
        let e = e.ok()?;
        let name = e.file_name();
        let b = name.as_encoded_bytes();
        if b.starts_with(prefix.as_bytes()) {
            n += 1;
            let mode = e.metadata().map_or(u32::MAX, |m| m.permissions().mode());
            let h = rop_contracts::msg::fnv1a(b.iter().copied().chain(mode.to_le_bytes()));
            sum = sum.wrapping_add(h);
        }
    }
    Some((n, sum))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("rop-watch-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn check(w: &mut ServiceWatch, d: &Path) {
        use std::os::unix::fs::PermissionsExt;
        assert!(w.changed(), "dirty before the first mark");
        w.mark();
        assert!(!w.changed(), "nothing happened since the mark");
        // Another run's file is not a change.
        std::fs::write(d.join("rop_other_1.service"), b"x").unwrap();
        assert!(!w.changed(), "another run's file");
        // The run's file, created writable: a change.
        let f = d.join("rop_mine_1.service");
        std::fs::write(&f, b"x").unwrap();
        assert!(w.changed(), "a new file of the run");
        assert!(w.changed(), "stays changed until marked");
        w.mark();
        assert!(!w.changed());
        // Made read-only (iceoryx2 finishing the config): a change.
        std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o400)).unwrap();
        assert!(w.changed(), "a mode change of the run's file");
        w.mark();
        std::fs::remove_file(&f).unwrap();
        assert!(w.changed(), "a removed file of the run");
        w.mark();
        assert!(!w.changed());
    }

    #[test]
    fn a_change_is_seen_once_per_mark_and_only_for_the_runs_files() {
        let d = dir("inotify");
        let mut w = ServiceWatch::new(&d, "rop_mine_");
        assert!(
            w.uses_inotify(),
            "inotify is available on the test machines"
        );
        check(&mut w, &d);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn without_inotify_the_directory_is_compared() {
        let d = dir("stamp");
        // A directory that does not exist yet: no watch, every check says changed.
        let missing = d.join("later");
        let mut w = ServiceWatch::new(&missing, "rop_mine_");
        assert!(!w.uses_inotify());
        w.mark();
        assert!(
            w.changed(),
            "an unreadable directory errs on the side of changed"
        );
        // Forced into the fallback: the same behaviour as with inotify.
        let mut fallback = ServiceWatch::with(&d, "rop_mine_", false);
        assert!(!fallback.uses_inotify());
        check(&mut fallback, &d);
        // The directory appears: the watch is armed at the next check, which says changed
        // (what happened before the watch is not known).
        std::fs::create_dir_all(&missing).unwrap();
        w.mark();
        assert!(w.uses_inotify(), "armed once the directory exists");
        std::fs::write(missing.join("rop_mine_2.service"), b"x").unwrap();
        assert!(w.changed());
        w.mark();
        assert!(!w.changed());
        std::fs::remove_dir_all(&d).unwrap();
    }
}
