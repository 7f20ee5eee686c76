//! A tool's output directory (`aadc sim`, `sweep`, `replay`, `log plot`): a set of files of
//! which one, the marker (`report.md`, `summary.md`), is written last and says the set is
//! complete.
//!
//! A run that stops part-way (an error, Ctrl-C, a full disk) must not leave files that look
//! like a finished result, nor a finished result mixed with an earlier run's files: so
//! [`OutDir::begin`] removes the old marker and the files of the tool's other layouts before
//! anything is flown, every file is written whole (into a hidden temporary file beside it,
//! then renamed over the name, so a reader sees the old file or the new one, never a torn
//! one; the figures too, encoded in memory by `plot`), and [`OutDir::finish`] writes the
//! marker last. [`say_on_interrupt`] makes SIGINT and
//! SIGTERM say so before the process ends. A write killed between the two leaves its hidden
//! temporary file: `begin` removes such leftovers (only names of that pattern) from the
//! directory and its subdirectories (a layout's, such as `aadc/`, one level down).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicPtr, AtomicUsize, Ordering};

use anyhow::Context as _;

/// An output directory being written; see the module documentation.
#[derive(Debug)]
pub struct OutDir {
    dir: PathBuf,
    marker: &'static str,
}

impl OutDir {
    /// Opens `dir` (created with its parents if missing) for a new set of files ending with
    /// `marker`: removes the old marker and each of `stale` (paths relative to `dir`: files
    /// this tool writes in another layout, which the new set would not replace), and then
    /// any of their directories left empty.
    pub fn begin(dir: &Path, marker: &'static str, stale: &[&str]) -> anyhow::Result<OutDir> {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating the output directory {}", dir.display()))?;
        for name in std::iter::once(&marker).chain(stale) {
            let path = dir.join(name);
            match std::fs::remove_file(&path) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => {
                    return Err(e)
                        .with_context(|| format!("removing {} of an earlier run", path.display()));
                }
            }
            if let Some(parent) = path.parent().filter(|p| *p != dir) {
                // Only an empty directory goes; one with the user's files stays.
                let _ = std::fs::remove_dir(parent);
            }
        }
        remove_partial_leftovers(dir, 1)?;
        Ok(OutDir {
            dir: dir.to_path_buf(),
            marker,
        })
    }

    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// `name` (relative to the directory) written whole; its directory is created if missing.
    pub fn write(&self, name: impl AsRef<Path>, contents: &[u8]) -> anyhow::Result<()> {
        let path = self.dir.join(name);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("creating {}", parent.display()))?;
        }
        write_whole(&path, contents)
    }

    /// Writes the marker, last: the set is complete.
    pub fn finish(self, contents: &[u8]) -> anyhow::Result<()> {
        self.write(self.marker, contents)
    }
}

/// The temporary file [`write_whole`] writes `name` into: `.NAME.PID.partial`.
fn partial_name(name: &str) -> String {
    format!(".{name}.{}.partial", std::process::id())
}

/// Whether `name` is one of [`partial_name`]'s: `.`, a name, `.`, digits, `.partial`.
fn is_partial_name(name: &str) -> bool {
    name.strip_prefix('.')
        .and_then(|n| n.strip_suffix(".partial"))
        .and_then(|n| n.rsplit_once('.'))
        .is_some_and(|(file, pid)| {
            !file.is_empty() && !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit())
        })
}

/// Removes the [`partial_name`] files a killed write left in `dir`, and in its
/// subdirectories down to `depth` levels.
fn remove_partial_leftovers(dir: &Path, depth: usize) -> anyhow::Result<()> {
    let entries = std::fs::read_dir(dir).with_context(|| format!("listing {}", dir.display()))?;
    for entry in entries {
        let entry = entry.with_context(|| format!("listing {}", dir.display()))?;
        let path = entry.path();
        let kind = entry
            .file_type()
            .with_context(|| format!("reading {}", path.display()))?;
        if kind.is_dir() && depth > 0 {
            remove_partial_leftovers(&path, depth - 1)?;
        } else if kind.is_file() && is_partial_name(&entry.file_name().to_string_lossy()) {
            std::fs::remove_file(&path).with_context(|| {
                format!(
                    "removing {}, left by a write that was killed",
                    path.display()
                )
            })?;
        }
    }
    Ok(())
}

/// Writes `contents` to `path` whole or not at all: into [`partial_name`] beside it, then
/// renamed over `path` (a rename within a directory is atomic).
pub fn write_whole(path: &Path, contents: &[u8]) -> anyhow::Result<()> {
    let name = path
        .file_name()
        .with_context(|| format!("writing {}: not a file name", path.display()))?;
    let partial = path.with_file_name(partial_name(&name.to_string_lossy()));
    let written = std::fs::write(&partial, contents).and_then(|()| std::fs::rename(&partial, path));
    if written.is_err() {
        let _ = std::fs::remove_file(&partial);
    }
    written.with_context(|| format!("writing {}", path.display()))
}

/// The message SIGINT and SIGTERM print (a leaked buffer: the handler may read it any time).
static MESSAGE: AtomicPtr<u8> = AtomicPtr::new(std::ptr::null_mut());
static MESSAGE_LEN: AtomicUsize = AtomicUsize::new(0);

/// From now on, SIGINT and SIGTERM print `message` (one line) on standard error and end the
/// process with status 128 + the signal's number, as the default action's would be seen by
/// a shell. For tools whose output is only complete once [`OutDir::finish`] has run.
pub fn say_on_interrupt(message: &str) {
    let text: &'static mut [u8] = format!("\n{message}\n").into_bytes().leak();
    MESSAGE_LEN.store(text.len(), Ordering::SeqCst);
    MESSAGE.store(text.as_mut_ptr(), Ordering::SeqCst);
    for signal in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: `on_signal` only calls async-signal-safe functions (write, _exit) and reads
        // two atomics; the sigaction struct is zeroed (no flags, empty mask) and then filled.
        unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            libc::sigemptyset(&mut action.sa_mask);
            libc::sigaction(signal, &action, std::ptr::null_mut());
        }
    }
}

extern "C" fn on_signal(signal: libc::c_int) {
    let text = MESSAGE.load(Ordering::SeqCst);
    let len = MESSAGE_LEN.load(Ordering::SeqCst);
    // SAFETY: `text` is null or a leaked buffer of at least `len` bytes (stored before the
    // pointer); write(2) and _exit(2) are async-signal-safe.
    unsafe {
        if !text.is_null() {
            libc::write(libc::STDERR_FILENO, text.cast(), len);
        }
        libc::_exit(128 + signal);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("aadc-outdir-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn a_new_set_removes_the_old_marker_and_the_other_layout_first() {
        let dir = scratch("begin");
        std::fs::create_dir_all(dir.join("aadc")).unwrap();
        std::fs::create_dir_all(dir.join("mine")).unwrap();
        for f in [
            "report.md",
            "comparison.json",
            "aadc/metrics.json",
            "mine/notes.txt",
        ] {
            std::fs::write(dir.join(f), "old").unwrap();
        }
        let out =
            OutDir::begin(&dir, "report.md", &["comparison.json", "aadc/metrics.json"]).unwrap();
        assert!(!dir.join("report.md").exists());
        assert!(!dir.join("comparison.json").exists());
        assert!(
            !dir.join("aadc").exists(),
            "an emptied directory of ours goes"
        );
        assert!(dir.join("mine/notes.txt").exists(), "other files stay");
        out.write("sub/metrics.json", b"new").unwrap();
        assert!(!dir.join("report.md").exists());
        out.finish(b"done").unwrap();
        assert_eq!(std::fs::read(dir.join("report.md")).unwrap(), b"done");
        assert_eq!(std::fs::read(dir.join("sub/metrics.json")).unwrap(), b"new");
        let left: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".partial"))
            .collect();
        assert!(left.is_empty(), "{left:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_new_set_removes_the_leftovers_of_killed_writes_and_nothing_else() {
        let dir = scratch("leftovers");
        std::fs::create_dir_all(dir.join("aadc/deeper")).unwrap();
        let leftovers = [".report.md.4242.partial", "aadc/.trace.csv.7.partial"];
        let others = [
            "notes.partial",
            ".notes.partial",
            ".notes.12a.partial",
            "..1.partial",
            ".x.1.partial.bak",
            "cases.partial.jsonl",
            "aadc/deeper/.trace.csv.7.partial",
        ];
        for f in leftovers.iter().chain(&others) {
            std::fs::write(dir.join(f), "x").unwrap();
        }
        // The leftover's name is the one a write makes.
        let made = partial_name("report.md");
        assert!(is_partial_name(&made), "{made}");
        let out = OutDir::begin(&dir, "report.md", &[]).unwrap();
        for f in leftovers {
            assert!(!dir.join(f).exists(), "{f} is left");
        }
        for f in others {
            assert!(dir.join(f).exists(), "{f} was removed");
        }
        out.finish(b"done").unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_partial_one() {
        let dir = scratch("fail");
        std::fs::create_dir_all(dir.join("report.md")).unwrap();
        std::fs::write(dir.join("report.md/keep"), "x").unwrap();
        // The name is a non-empty directory: the rename fails, the old entry stays.
        let err = write_whole(&dir.join("report.md"), b"new").unwrap_err();
        assert!(format!("{err:#}").contains("report.md"), "{err:#}");
        assert!(dir.join("report.md/keep").exists());
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
