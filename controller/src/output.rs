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

use std::fs::OpenOptions;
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
}
