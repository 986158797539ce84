//! Output paths checked before any work starts.
//!
//! Every command checks each of its output paths (`--out`, `--plot`, `--record`,
//! `--posterior-plot`, and the files a command derives from them) with [`check_outputs`] before
//! it builds anything, so that a path that cannot be written fails at once with exit code 2
//! and a message naming the flag and the path, instead of after minutes of work.
//!
//! The rule, the same for every command: **a missing parent directory is created** (like
//! `mkdir -p`); a parent that cannot be created (a file in the way, no permission), a path that
//! is a directory, or a file that cannot be opened for writing is an error. The check opens the
//! file for appending (an existing file is not truncated) and removes it again if the check
//! created it, so a command that fails later leaves no empty file behind.
//!
//! A running job owns its output: [`lock_output`] takes an exclusive advisory lock (`flock`) on
//! `<path>.lock` beside the output and holds it until the job ends (the kernel releases it
//! when the process dies, also of SIGKILL). A second job given the same output path is refused
//! with exit code 2 and a message naming the path and the process that holds it, before it
//! starts any child or writes anything.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, Write};
use std::os::unix::fs::MetadataExt;
use std::os::unix::io::AsRawFd;
use std::path::{Path, PathBuf};

/// An output path that cannot be written: the binaries exit with code 2.
#[derive(Debug, thiserror::Error)]
#[error("{flag} {}: {reason}", path.display())]
pub struct OutputError {
    /// The flag that named the path (or the flag it derives from).
    pub flag: String,
    /// The path.
    pub path: PathBuf,
    /// Why it cannot be written, as a sentence fragment.
    pub reason: String,
}

/// Checks that `path` (given by `flag`) can be written, creating its parent directory if it is
/// missing.
pub fn check_output(flag: &str, path: &Path) -> Result<(), OutputError> {
    let fail = |reason: String| OutputError {
        flag: flag.to_string(),
        path: path.to_path_buf(),
        reason,
    };
    if path.as_os_str().is_empty() {
        return Err(fail("the path is empty".into()));
    }
    if path.is_dir() {
        return Err(fail(
            "is a directory; give a file name inside it".to_string(),
        ));
    }
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        // A file in the way reads better than the OS's "File exists".
        if let Some(file) = parent.ancestors().find(|a| a.is_file()) {
            return Err(fail(format!(
                "cannot create its directory {}: {} is a file",
                parent.display(),
                file.display()
            )));
        }
        std::fs::create_dir_all(parent).map_err(|e| {
            fail(format!(
                "cannot create its directory {}: {e}",
                parent.display()
            ))
        })?;
    }
    let existed = path.symlink_metadata().is_ok();
    OpenOptions::new()
        .append(true)
        .create(true)
        .open(path)
        .map_err(|e| fail(format!("cannot be written: {e}")))?;
    if !existed {
        // Only what this check created; a failure to remove it is harmless (the command will
        // write the file anyway).
        let _ = std::fs::remove_file(path);
    }
    Ok(())
}

/// Checks every given path, `(flag, path)`; absent optional outputs (`None`) are skipped.
pub fn check_outputs<'a>(
    outputs: impl IntoIterator<Item = (&'a str, Option<&'a Path>)>,
) -> Result<(), OutputError> {
    for (flag, path) in outputs {
        if let Some(p) = path {
            check_output(flag, p)?;
        }
    }
    Ok(())
}

/// Creates the directory `dir` (derived from the output of `flag`) if it is missing.
pub fn prepare_dir(flag: &str, dir: &Path) -> Result<(), OutputError> {
    std::fs::create_dir_all(dir).map_err(|e| OutputError {
        flag: flag.to_string(),
        path: dir.to_path_buf(),
        reason: format!("cannot create this directory: {e}"),
    })
}

/// The lock file of an output path: `<path>.lock` beside it.
pub fn lock_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".lock");
    path.with_file_name(name)
}

/// An output path owned by this process ([`lock_output`]): the lock is held while this value
/// lives; dropping it removes the lock file and releases the lock.
#[derive(Debug)]
pub struct OutputLock {
    // Held open: the lock lives with the open file.
    _file: File,
    path: PathBuf,
}

impl OutputLock {
    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for OutputLock {
    fn drop(&mut self) {
        // Removed while still locked: a job that opened the file meanwhile finds, once it holds
        // the lock, that the path no longer names its file, and opens the path again.
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Takes the exclusive lock of the output `path` (given by `flag`; its parent directory must
/// exist: [`check_output`] first), writing this process's id into the lock file. Fails if
/// another process holds it, naming the path and that process.
pub fn lock_output(flag: &str, path: &Path) -> Result<OutputLock, OutputError> {
    let lock = lock_path(path);
    let fail = |reason: String| OutputError {
        flag: flag.to_string(),
        path: path.to_path_buf(),
        reason,
    };
    // A few rounds: the holder may remove the file between our open and our lock.
    for _ in 0..100 {
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&lock)
            .map_err(|e| {
                fail(format!(
                    "cannot create its lock file {}: {e}",
                    lock.display()
                ))
            })?;
        // SAFETY: flock on a file descriptor this function owns.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            let e = std::io::Error::last_os_error();
            if e.raw_os_error() != Some(libc::EWOULDBLOCK) {
                return Err(fail(format!("cannot lock {}: {e}", lock.display())));
            }
            return Err(fail(format!(
                "is the output of a running job: {} holds its lock {}; wait for it to end, or \
                 give this run another output path",
                holder(&mut file),
                lock.display()
            )));
        }
        let same = match (file.metadata(), std::fs::metadata(&lock)) {
            (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
            _ => false,
        };
        if !same {
            continue;
        }
        let written = file
            .set_len(0)
            .and_then(|()| file.rewind())
            .and_then(|()| writeln!(file, "{}", std::process::id()))
            .and_then(|()| file.flush());
        if let Err(e) = written {
            return Err(fail(format!(
                "cannot write its lock file {}: {e}",
                lock.display()
            )));
        }
        return Ok(OutputLock {
            _file: file,
            path: lock,
        });
    }
    Err(fail(format!(
        "its lock file {} keeps being replaced by other jobs",
        lock.display()
    )))
}

/// The holder of a lock file, described by the process id it wrote (which it writes just after
/// taking the lock: read again briefly while the file is empty).
fn holder(file: &mut File) -> String {
    for _ in 0..50 {
        let mut text = String::new();
        if file.rewind().is_ok() && file.read_to_string(&mut text).is_ok() {
            if let Ok(pid) = text.trim().parse::<u32>() {
                return format!("process {pid}");
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    "another process".to_string()
}

/// Checks every given output ([`check_outputs`]) and takes the lock of each
/// ([`lock_output`]); the locks are held while the returned value lives.
pub fn check_and_lock<'a>(
    outputs: impl IntoIterator<Item = (&'a str, Option<&'a Path>)>,
) -> Result<Vec<OutputLock>, OutputError> {
    let outputs: Vec<(&str, &Path)> = outputs
        .into_iter()
        .filter_map(|(f, p)| p.map(|p| (f, p)))
        .collect();
    for &(flag, path) in &outputs {
        check_output(flag, path)?;
    }
    outputs
        .into_iter()
        .map(|(flag, path)| lock_output(flag, path))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("gpc-output-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_missing_parent_is_created_and_no_file_is_left_behind() {
        let d = scratch("parent");
        let p = d.join("a/b/out.json");
        check_output("--out", &p).unwrap();
        assert!(d.join("a/b").is_dir());
        assert!(!p.exists(), "the check must not leave an empty file");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn an_existing_file_is_kept_intact() {
        let d = scratch("existing");
        let p = d.join("out.json");
        std::fs::write(&p, "keep me").unwrap();
        check_output("--out", &p).unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "keep me");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn unwritable_paths_name_the_flag_and_the_path() {
        let d = scratch("bad");
        let file = d.join("plain-file");
        std::fs::write(&file, "").unwrap();
        let under_file = file.join("out.json");
        let e = check_output("--plot", &under_file).unwrap_err();
        let msg = e.to_string();
        assert!(msg.starts_with("--plot "), "{msg}");
        assert!(msg.contains(&under_file.display().to_string()), "{msg}");
        assert!(msg.contains("cannot create its directory"), "{msg}");
        let e = check_output("--out", &d).unwrap_err();
        assert!(e.to_string().contains("is a directory"), "{e}");
        assert!(check_output("--out", Path::new("")).is_err());
        let e =
            check_outputs([("--out", None), ("--record", Some(under_file.as_path()))]).unwrap_err();
        assert_eq!(e.flag, "--record");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_locked_output_is_refused_naming_the_path_and_the_holder_until_released() {
        let d = scratch("lock");
        let p = d.join("run.json");
        let first = lock_output("--out", &p).unwrap();
        assert_eq!(first.path(), d.join("run.json.lock"));
        let text = std::fs::read_to_string(first.path()).unwrap();
        assert_eq!(text.trim(), std::process::id().to_string());
        // flock locks belong to the open file: a second open in this process conflicts as a
        // second process would.
        let e = lock_output("--out", &p).unwrap_err();
        let msg = e.to_string();
        assert!(msg.starts_with(&format!("--out {}", p.display())), "{msg}");
        assert!(
            msg.contains(&format!("process {} holds its lock", std::process::id())),
            "{msg}"
        );
        // Another output in the same directory is free.
        let other = lock_output("--out", &d.join("other.json")).unwrap();
        drop(first);
        assert!(
            !d.join("run.json.lock").exists(),
            "the lock file is removed"
        );
        let again = lock_output("--out", &p).unwrap();
        drop((again, other));
        // A lock file left by a dead job (no lock held) is taken over.
        std::fs::write(d.join("run.json.lock"), "999999999\n").unwrap();
        let taken = lock_output("--out", &p).unwrap();
        let text = std::fs::read_to_string(taken.path()).unwrap();
        assert_eq!(text.trim(), std::process::id().to_string());
        drop(taken);
        let locks = check_and_lock([("--out", Some(p.as_path())), ("--plot", None)]).unwrap();
        assert_eq!(locks.len(), 1);
        assert!(check_and_lock([("--out", Some(p.as_path()))]).is_err());
        drop(locks);
        let _ = std::fs::remove_dir_all(&d);
    }
}
