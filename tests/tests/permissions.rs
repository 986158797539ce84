//! Another user cannot use a live channel: with a plant-sim and a `controller run` of this user
//! (root, as the tests run here) on a channel, the user `nobody` can neither start a plant-sim
//! or a controller on it (non-zero exit, a permission error on stderr) nor open, read or write
//! any of the channel's iceoryx2 files (its services' static configs under the iceoryx2 root
//! directory, their dynamic configs, data segments and connections in `/dev/shm`), which are
//! the owner's only (no group or other permission bits). The pair runs on undisturbed.
//!
//! Skipped with a printed reason when the tests do not run as root, there is no user `nobody`,
//! or neither `setpriv` nor `runuser` is there; `GPC_REQUIRE_PERMISSIONS=1` makes a skip a
//! failure.

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;
use system_tests::*;

const LONG: Duration = Duration::from_secs(120);

/// Where iceoryx2 0.10 keeps its files by default: the root directory of its static files and
/// sockets, and POSIX shared memory.
const ICEORYX2_ROOT: &str = "/tmp/iceoryx2";
const SHM: &str = "/dev/shm";

/// Prints why the test is skipped, or fails with it under `GPC_REQUIRE_PERMISSIONS=1`.
fn skip(reason: &str) {
    if std::env::var("GPC_REQUIRE_PERMISSIONS").as_deref() == Ok("1") {
        panic!("permissions test required (GPC_REQUIRE_PERMISSIONS=1) but: {reason}");
    }
    eprintln!("permissions: skipped: {reason}");
}

/// How to run a command as `nobody`: the program and its leading arguments.
fn as_nobody_prefix() -> Result<Vec<String>, String> {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        return Err("the tests do not run as root: no other user to switch to".into());
    }
    let id = Command::new("id").args(["-u", "nobody"]).output();
    if !id.is_ok_and(|o| o.status.success()) {
        return Err("there is no user nobody".into());
    }
    let works = |prefix: &[&str]| {
        Command::new(prefix[0])
            .args(&prefix[1..])
            .arg("true")
            .status()
            .is_ok_and(|s| s.success())
    };
    let setpriv = [
        "setpriv",
        "--reuid=nobody",
        "--regid=nogroup",
        "--clear-groups",
        "--",
    ];
    let runuser = ["runuser", "-u", "nobody", "--"];
    for p in [&setpriv[..], &runuser[..]] {
        if works(p) {
            return Ok(p.iter().map(|s| s.to_string()).collect());
        }
    }
    Err("neither setpriv nor runuser can run a command as nobody".into())
}

/// What a command run as `nobody` gave: its exit status and its stderr.
struct Outcome {
    status: std::process::ExitStatus,
    stderr: String,
}

fn run_as_nobody(prefix: &[String], program: &str, args: &[&str]) -> Outcome {
    let mut cmd = Command::new(&prefix[0]);
    cmd.args(&prefix[1..]).arg(program).args(args);
    // A directory nobody can enter as its working directory.
    cmd.current_dir("/");
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("running {program} as nobody: {e}"));
    Outcome {
        status: out.status,
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// `name` as a program `nobody` can run: the workspace binary if nobody can execute it where it
/// is, else a copy (mode 0755) in `dir` (mode 0755).
fn runnable_by_nobody(prefix: &[String], name: &str, dir: &Path) -> Result<PathBuf, String> {
    let original = bin(name);
    let executable = |p: &Path| {
        run_as_nobody(prefix, "test", &["-x", p.to_str().unwrap()])
            .status
            .success()
    };
    if executable(&original) {
        return Ok(original);
    }
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    let copy = dir.join(name);
    std::fs::copy(&original, &copy).unwrap();
    std::fs::set_permissions(&copy, std::fs::Permissions::from_mode(0o755)).unwrap();
    if executable(&copy) {
        return Ok(copy);
    }
    Err(format!(
        "nobody cannot execute {} nor a copy of it in {}",
        original.display(),
        dir.display()
    ))
}

/// The files of `dir` (not recursing), with their metadata.
fn files_in(dir: &Path) -> Vec<(PathBuf, std::fs::Metadata)> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    entries
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let p = e.path();
            let m = std::fs::symlink_metadata(&p).ok()?;
            (!m.is_dir()).then_some((p, m))
        })
        .collect()
}

/// Every file under `dir`, recursively.
fn files_under(dir: &Path) -> Vec<(PathBuf, std::fs::Metadata)> {
    let mut out = files_in(dir);
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.filter_map(|e| e.ok()) {
            if e.path().is_dir() {
                out.extend(files_under(&e.path()));
            }
        }
    }
    out
}

/// The value of `key = N` in a static config's text.
fn toml_u64(text: &str, key: &str) -> Option<u64> {
    text.lines()
        .filter_map(|l| l.split_once('='))
        .find(|(k, _)| k.trim() == key)
        .and_then(|(_, v)| v.trim().parse().ok())
}

/// The parts of a file name between `iox2_` and its extension, split at `_`.
fn name_parts(p: &Path) -> Vec<String> {
    let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
    let stem = name.split('.').next().unwrap_or("");
    stem.strip_prefix("iox2_")
        .unwrap_or(stem)
        .split('_')
        .map(str::to_string)
        .collect()
}

/// The channel's iceoryx2 files, found by name. Each of its services has a static config
/// `<root>/services/iox2_<service hash>.service` whose text holds the service name and its
/// unique id, which names the service's dynamic config in shared memory
/// (`iox2_<..>_<id>.dynamic`). The nodes with ports on the channel have a directory
/// `<root>/nodes/<node id>/` holding `iox2_<service hash>.service_tag` for each of their
/// services and `iox2_<port id>.port_tag` for each port; the port ids name the data segments
/// (`.data`), connections (`.connection`) and event resources (`.event_mgmt` in shared memory,
/// `.event` sockets in the root directory). Returns the service hashes and the files.
fn channel_files(channel: &str) -> (Vec<String>, Vec<(PathBuf, std::fs::Metadata)>) {
    let root = Path::new(ICEORYX2_ROOT);
    let mut hashes = Vec::new();
    let mut tokens = std::collections::BTreeSet::new();
    for (p, _) in files_in(&root.join("services")) {
        let text = std::fs::read_to_string(&p).unwrap_or_default();
        if !text.contains(&format!("service_name = \"{channel}/")) {
            continue;
        }
        let hash = name_parts(&p).concat();
        if let (Some(payload), Some(unique)) = (
            toml_u64(&text, "payload_value"),
            toml_u64(&text, "unique_value"),
        ) {
            tokens.insert((((unique as u128) << 64) | payload as u128).to_string());
        }
        tokens.insert(hash.clone());
        hashes.push(hash);
    }
    let mut nodes = Vec::new();
    if let Ok(entries) = std::fs::read_dir(root.join("nodes")) {
        for dir in entries.filter_map(|e| e.ok()).map(|e| e.path()) {
            if !dir.is_dir() {
                continue;
            }
            // The ids of its services and ports (not `iox2_node.details`).
            let tags: Vec<Vec<String>> = files_in(&dir)
                .iter()
                .filter(|(p, _)| {
                    let n = p.to_string_lossy();
                    n.ends_with(".service_tag") || n.ends_with(".port_tag")
                })
                .map(|(p, _)| name_parts(p))
                .collect();
            if !tags.iter().any(|t| t.iter().any(|x| hashes.contains(x))) {
                continue;
            }
            for t in tags {
                tokens.extend(t);
            }
            let id = dir.file_name().unwrap().to_string_lossy().into_owned();
            tokens.insert(id.clone());
            nodes.push(id);
        }
    }
    let mut files: Vec<(PathBuf, std::fs::Metadata)> = files_under(root)
        .into_iter()
        .chain(files_in(Path::new(SHM)))
        .filter(|(p, _)| {
            let in_node_dir = p
                .parent()
                .and_then(|d| d.file_name())
                .is_some_and(|d| nodes.iter().any(|n| d.to_string_lossy() == *n));
            in_node_dir || name_parts(p).iter().any(|x| tokens.contains(x))
        })
        .collect();
    files.sort_by(|a, b| a.0.cmp(&b.0));
    (hashes, files)
}

#[test]
fn another_user_can_neither_join_nor_read_nor_write_a_live_channel() {
    let prefix = match as_nobody_prefix() {
        Ok(p) => p,
        Err(reason) => return skip(&reason),
    };
    let test = "permissions";
    let dir = scratch_dir(test);
    let bins = dir.join("bin");
    std::fs::create_dir_all(&bins).unwrap();
    let (plant_bin, ctrl_bin) = match (
        runnable_by_nobody(&prefix, "plant-sim", &bins),
        runnable_by_nobody(&prefix, "controller", &bins),
    ) {
        (Ok(p), Ok(c)) => (p, c),
        (Err(e), _) | (_, Err(e)) => return skip(&e),
    };
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();

    let channel = unique_channel(test);
    let (cj, pj) = (dir.join("c.json"), dir.join("p.json"));
    let mut ctrl = start_controller(
        "controller",
        &channel,
        &["--out", path_str(&cj)],
        &dir,
        LONG,
    );
    let mut plant = Proc::spawn(
        "plant-sim",
        &bin("plant-sim"),
        &[
            "--channel",
            &channel,
            "--duration",
            "8",
            "--rest-angle",
            "1.5707963267948966",
            "--out",
            path_str(&pj),
        ],
        &dir,
    );
    let mut watch = PlantWatch::new(&channel, "systest-permissions");
    assert!(
        watch.until(LONG, |t| t.commands_received >= 20),
        "loop never closed: {}",
        plant.stderr()
    );

    // The channel's files: six services (state, command, their events, two telemetries).
    let (hashes, files) = channel_files(&channel);
    assert!(
        hashes.len() >= 6,
        "the channel's services under {ICEORYX2_ROOT}/services: {hashes:?}"
    );
    let names: Vec<String> = files.iter().map(|(p, _)| p.display().to_string()).collect();
    for kind in [
        ".service",
        ".dynamic",
        ".data",
        ".connection",
        ".event_mgmt",
        ".event",
        ".node_monitor",
    ] {
        assert!(
            names
                .iter()
                .any(|n| n.contains(kind) && !n.contains(&format!("{kind}_"))),
            "no {kind} file of the channel found:\n{}",
            names.join("\n")
        );
    }
    // SAFETY: geteuid has no preconditions.
    let me = unsafe { libc::geteuid() };
    let mut wide = Vec::new();
    for (p, m) in &files {
        eprintln!("{:o} {} {}", m.mode() & 0o7777, m.uid(), p.display());
        assert_eq!(m.uid(), me, "{} is not this user's", p.display());
        if m.mode() & 0o077 != 0 {
            wide.push(format!("{:o} {}", m.mode() & 0o7777, p.display()));
        }
    }
    assert!(
        wide.is_empty(),
        "the channel's files with group or other permissions:\n{}",
        wide.join("\n")
    );

    // nobody runs the real binaries on the channel: refused, with a permission error. (The
    // demo's output goes to a directory nobody may write, so that only the channel refuses it.)
    let theirs = dir.join("nobody");
    std::fs::create_dir_all(&theirs).unwrap();
    std::fs::set_permissions(&theirs, std::fs::Permissions::from_mode(0o777)).unwrap();
    let demo_out = theirs.join("run.json");
    let attempts: [(&Path, Vec<&str>); 3] = [
        (&plant_bin, vec!["--channel", &channel, "--duration", "1"]),
        (&ctrl_bin, vec!["run", "--channel", &channel]),
        (
            &ctrl_bin,
            vec![
                "demo",
                "--channel",
                &channel,
                "--duration",
                "1",
                "--out",
                path_str(&demo_out),
            ],
        ),
    ];
    for (program, args) in &attempts {
        eprintln!("as nobody: {} {args:?}", program.display());
        let o = run_as_nobody(&prefix, path_str(program), args);
        assert!(
            !o.status.success(),
            "{} {args:?} as nobody succeeded:\n{}",
            program.display(),
            o.stderr
        );
        assert!(
            !o.stderr.contains("panicked"),
            "{} {args:?}:\n{}",
            program.display(),
            o.stderr
        );
        assert!(
            o.stderr.contains("ermission"),
            "{} {args:?} as nobody: no permission error named:\n{}",
            program.display(),
            o.stderr
        );
    }

    // nobody opens the channel's files directly: neither reading nor writing (an append that
    // would write nothing) is allowed.
    for (p, m) in &files {
        let path = path_str(p);
        if !m.is_file() {
            continue; // the event sockets: their mode is checked above
        }
        // This user can read it (the attempt below is refused for the permissions only).
        let own = Command::new("head")
            .args(["-c", "1", path])
            .output()
            .unwrap();
        assert!(own.status.success(), "{path}: {own:?}");
        let read = run_as_nobody(&prefix, "head", &["-c", "1", path]);
        assert!(
            !read.status.success(),
            "nobody read {path}:\n{}",
            read.stderr
        );
        let write = run_as_nobody(&prefix, "sh", &["-c", ": >> \"$1\"", "sh", path]);
        assert!(
            !write.status.success(),
            "nobody opened {path} for writing:\n{}",
            write.stderr
        );
    }

    // The pair ran on undisturbed.
    let ps = plant.wait(LONG);
    assert!(ps.success(), "plant: {ps}\n{}", plant.stderr());
    let cs = ctrl.terminate(Duration::from_secs(30));
    assert!(cs.success(), "controller: {cs}\n{}", ctrl.stderr());
    plant.assert_no_panic();
    ctrl.assert_no_panic();
    let p = read_plant(&pj);
    assert_eq!(p.steps, 8000, "{p:#?}");
    assert_eq!(p.commands_rejected, 0, "{p:#?}");
    let c = read_controller(&cj);
    assert_eq!(c.report.counters.plant_restarts, 0, "{c:#?}");
    assert_eq!(c.report.messages.states_rejected, 0, "{c:#?}");
    let _ = std::fs::remove_dir_all(&dir);
}
