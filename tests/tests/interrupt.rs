//! Ctrl-C: SIGINT to the whole process group (what a terminal sends) and to the process alone.
//! `controller soak` stops its children, judges only the complete episodes (every check passes
//! but the host's deadline misses, which are asserted as its counts) and exits 130;
//! `controller demo` writes its summary and exits 130; `controller campaign` writes the draws
//! it finished, marked `interrupted`, and exits 130. SIGHUP (a terminal or an ssh session
//! closing) to a demo's or a soak's group, or to a campaign, counts as an interruption the same
//! way; and a SIGKILLed demo leaves no child running.
//!
//! The tests run one at a time (a lock): a soak's comparison with the in-process loop must not
//! share the machine with a second soak or a campaign on both cores.

use controller::campaign::Kind;
use controller::runtime::demo::DemoReport;
use controller::runtime::soak::SoakReport;
use std::os::unix::process::ExitStatusExt;
use std::sync::Mutex;
use std::time::Duration;
use system_tests::*;

const LONG: Duration = Duration::from_secs(600);

/// One test at a time.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// Starts a soak of six 5 s episodes in its own process group, waits until two episodes are
/// complete (the soak printed their lines), interrupts it with `interrupt`, and checks what it
/// leaves.
fn interrupted_soak(test: &str, interrupt: impl FnOnce(&Proc)) {
    let _one = one_at_a_time();
    let dir = scratch_dir(test);
    let channel = unique_channel(test);
    let out = dir.join("soak.json");
    let mut soak = Proc::spawn_own_group(
        "soak",
        &bin("controller"),
        &[
            "soak",
            "--channel",
            &channel,
            "--duration",
            "30",
            "--episode",
            "5",
            "--settle",
            "3",
            "--seed",
            "2",
            // The host decides the deadline checks: asserted as counts, not against a limit.
            "--max-miss-fraction",
            HOST_TIMING_UNJUDGED,
            "--out",
            out.to_str().unwrap(),
        ],
        &dir,
    );
    assert!(
        wait_for(LONG, || soak.stdout().contains("episode     2/6")
            || soak.exited().is_some()),
        "no second episode:\n{}",
        soak.stdout()
    );
    assert!(
        soak.exited().is_none(),
        "the soak ended early:\n{}",
        soak.stderr()
    );
    interrupt(&soak);
    let s = soak.wait(LONG);
    soak.assert_no_panic();
    assert_eq!(
        s.code(),
        Some(130),
        "{s}\nstdout:\n{}\nstderr:\n{}",
        soak.stdout(),
        soak.stderr()
    );
    let r: SoakReport = read(&out);
    assert!(r.interrupted, "{r:#?}");
    let done = r.episodes as u64;
    assert!((2..6).contains(&done), "{done} episodes:\n{r:#?}");
    assert_eq!(r.checks.len(), 12, "{r:#?}");
    assert_soak_checks_pass_but_host_timing(&r);
    // Only the complete episodes are counted: 501 states and 5000 steps each.
    assert_eq!(r.totals.states_published, done * 501, "{r:#?}");
    assert_eq!(r.totals.plant_steps, done * 5000, "{r:#?}");
    assert_eq!(r.totals.states_unaccounted, 0, "{r:#?}");
    assert!(
        soak.stdout().contains("it is left out"),
        "{}",
        soak.stdout()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ctrl_c_to_the_soaks_process_group_exits_130_and_judges_the_complete_episodes() {
    interrupted_soak("soak-sigint-group", |p| p.signal_group(libc::SIGINT));
}

#[test]
fn sigint_to_the_soak_alone_exits_130_and_judges_the_complete_episodes() {
    interrupted_soak("soak-sigint", |p| p.signal(libc::SIGINT));
}

/// The demo under Ctrl-C to its group: the plant and the controller stop with their outputs,
/// the demo writes its summary of the run so far (marked) and exits 130.
#[test]
fn ctrl_c_to_the_demos_process_group_writes_the_summary_and_exits_130() {
    let _one = one_at_a_time();
    let test = "demo-sigint-group";
    let dir = scratch_dir(test);
    let out = dir.join("run.json");
    let mut demo = Proc::spawn_own_group(
        "demo",
        &bin("controller"),
        &["demo", "--duration", "60", "--out", out.to_str().unwrap()],
        &dir,
    );
    assert!(
        wait_for(LONG, || demo.stdout().contains("cmds sent/recv/lost")
            || demo.exited().is_some()),
        "no status line:\n{}",
        demo.stderr()
    );
    // Without --channel it runs on a channel of its own.
    let own = format!("channel \"demo-{}\"", demo.pid());
    assert!(demo.stdout().contains(&own), "{}", demo.stdout());
    interrupted_demo(&mut demo, libc::SIGINT, &out);
    let _ = std::fs::remove_dir_all(&dir);
}

/// SIGINT to a campaign: it writes the draws finished so far, marked, and exits 130.
/// The campaign is sized to run for minutes (a 3 s loop takes ~4 ms): the signal goes after
/// the first progress line that counts finished loops, ~10 s in.
#[test]
fn an_interrupted_campaign_writes_the_draws_it_finished_and_exits_130() {
    interrupted_campaign("campaign-sigint", libc::SIGINT);
}

/// SIGHUP (its terminal or ssh session closing) interrupts a campaign as SIGINT does.
#[test]
fn sighup_to_a_campaign_writes_the_draws_it_finished_and_exits_130() {
    default_sighup();
    interrupted_campaign("campaign-sighup", libc::SIGHUP);
}

/// SIGHUP to the soak's group is an interruption like Ctrl-C: the complete episodes are
/// judged and written, exit 130.
#[test]
fn sighup_to_the_soaks_process_group_exits_130_and_judges_the_complete_episodes() {
    default_sighup();
    interrupted_soak("soak-sighup-group", |p| p.signal_group(libc::SIGHUP));
}

/// Under nohup (a CI started so) SIGHUP is ignored, the children inherit that and keep it, as
/// nohup asks; a terminal's session does not ignore it: the children start with the default.
fn default_sighup() {
    // SAFETY: no thread of this test binary handles SIGHUP; the disposition is inherited by
    // the children it spawns.
    unsafe { libc::signal(libc::SIGHUP, libc::SIG_DFL) };
}

/// A campaign sized to run for minutes, interrupted by `sig` after its first progress line.
fn interrupted_campaign(test: &str, sig: i32) {
    let _one = one_at_a_time();
    const DRAWS: usize = 40_000;
    let dir = scratch_dir(test);
    let out = dir.join("c.json");
    let mut campaign = Proc::spawn_own_group(
        "campaign",
        &bin("controller"),
        &[
            "campaign",
            "--draws",
            &DRAWS.to_string(),
            "--duration",
            "3",
            "--scenario",
            "50:3",
            "--controllers",
            "robust,nominal",
            "--out",
            out.to_str().unwrap(),
        ],
        &dir,
    );
    // Its stderr is a file: a plain progress line at the start and every 10 s.
    let progressed = |p: &Proc| {
        p.stderr()
            .lines()
            .filter_map(|l| l.strip_prefix("campaign: "))
            .filter_map(|l| l.split('/').next()?.parse::<u64>().ok())
            .any(|done| done > 0)
    };
    assert!(
        wait_for(LONG, || progressed(&campaign)
            || campaign.exited().is_some()),
        "no progress line:\n{}",
        campaign.stderr()
    );
    campaign.signal(sig);
    let s = campaign.wait(LONG);
    campaign.assert_no_panic();
    assert_eq!(s.code(), Some(130), "{s}\n{}", campaign.stderr());
    let r = read_campaign(&out);
    assert!(r.interrupted);
    let scenario = &r.scenarios[0];
    let robust = scenario
        .get(Kind::Robust)
        .expect("the robust draws finished");
    let draws = &robust.draws;
    assert!(!draws.is_empty() && draws.len() < DRAWS, "{}", draws.len());
    assert_eq!(robust.summary.draws, draws.len());
    let index: Vec<usize> = draws.iter().map(|d| d.draw).collect();
    assert!(index.windows(2).all(|w| w[0] < w[1]), "{index:?}");
    assert!(index.iter().all(|&i| i < DRAWS));

    // The document says how many draws each selected controller finished, the missing one too.
    let nominal = scenario.get(Kind::Nominal).map_or(0, |c| c.draws.len());
    let ran = r
        .draws_run
        .as_ref()
        .expect("draws_run in an interrupted document");
    assert_eq!(ran.len(), 1, "{ran:?}");
    assert_eq!(
        (ran[0].control_hz, ran[0].torque_bound, ran[0].draws),
        (Some(50.0), Some(3.0), DRAWS),
        "{ran:?}"
    );
    let counts: Vec<(&str, usize)> = ran[0]
        .controllers
        .iter()
        .map(|c| (c.controller.as_str(), c.finished))
        .collect();
    assert_eq!(counts, [("robust", draws.len()), ("nominal", nominal)]);
    // The last progress line counts the loops that finished (one per finished draw here), not
    // the planned total; the line after it names each controller's finished draws.
    let err = campaign.stderr();
    let done = draws.len() + nominal;
    let total = 2 * DRAWS;
    let last_progress = err
        .lines()
        .rfind(|l| l.starts_with("campaign: ") && l.contains(" closed loops done ("))
        .unwrap_or_else(|| panic!("no progress line:\n{err}"));
    assert!(
        last_progress.starts_with(&format!("campaign: {done}/{total} closed loops done (")),
        "{last_progress}\n{err}"
    );
    let summary = format!(
        "campaign: interrupted after {done} of {total} closed loops: robust {}/{DRAWS} draws, \
         nominal {nominal}/{DRAWS} draws (50 Hz, +-3)",
        draws.len()
    );
    assert!(err.contains(&summary), "{summary}\n{err}");
    // The table says it was interrupted and what it lacks.
    let out_text = campaign.stdout();
    assert!(out_text.contains("INTERRUPTED"), "{out_text}");
    let robust_note = format!("robust at 50 Hz, +-3 ({} of {DRAWS} draws)", draws.len());
    assert!(out_text.contains(&robust_note), "{robust_note}\n{out_text}");
    let nominal_note = match nominal {
        0 => "Missing (no draw ran): nominal at 50 Hz, +-3.".to_string(),
        n => format!("nominal at 50 Hz, +-3 ({n} of {DRAWS} draws)"),
    };
    assert!(
        out_text.contains(&nominal_note),
        "{nominal_note}\n{out_text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The pids of a demo's plant-sim and controller, from its first line
/// (`... (plant-sim pid P, controller pid C)`).
fn demo_children(stdout: &str) -> [u32; 2] {
    let pid_after = |key: &str| -> u32 {
        let rest = &stdout[stdout
            .find(key)
            .unwrap_or_else(|| panic!("no {key:?} in:\n{stdout}"))
            + key.len()..];
        let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
        digits
            .parse()
            .unwrap_or_else(|_| panic!("no pid after {key:?}:\n{stdout}"))
    };
    [pid_after("plant-sim pid "), pid_after("controller pid ")]
}

/// Whether `pid` runs (a zombie that nobody reaped has ended: only its entry is left).
fn running(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => {
            let state = stat.rsplit_once(')').map(|(_, r)| r.trim_start());
            !matches!(state.and_then(|s| s.chars().next()), Some('Z' | 'X') | None)
        }
        Err(_) => false,
    }
}

/// Sends `sig` to a running 60 s demo's process group: it exits 130 without a panic, and its
/// summary at `out` is marked interrupted, shorter than 60 s, with commands applied.
fn interrupted_demo(demo: &mut Proc, sig: i32, out: &std::path::Path) -> DemoReport {
    demo.signal_group(sig);
    let s = demo.wait(LONG);
    demo.assert_no_panic();
    assert_eq!(
        s.code(),
        Some(130),
        "{s}\n{}\n{}",
        demo.stdout(),
        demo.stderr()
    );
    let r: DemoReport = read(out);
    assert!(r.interrupted, "{r:#?}");
    assert!(r.duration_s > 0.0 && r.duration_s < 60.0, "{r:#?}");
    assert!(r.messages.commands_applied > 0, "{r:#?}");
    r
}

/// Starts `controller demo --duration 60` in its own process group on a channel of its own
/// and waits for its first status line; returns it with its children's pids.
fn running_demo(test: &str, out: &std::path::Path, dir: &std::path::Path) -> (Proc, [u32; 2]) {
    let mut demo = Proc::spawn_own_group(
        "demo",
        &bin("controller"),
        &["demo", "--duration", "60", "--out", out.to_str().unwrap()],
        dir,
    );
    assert!(
        wait_for(LONG, || demo.stdout().contains("cmds sent/recv/lost")
            || demo.exited().is_some()),
        "{test}: no status line:\n{}",
        demo.stderr()
    );
    assert!(demo.exited().is_none(), "{}", demo.stderr());
    let children = demo_children(&demo.stdout());
    for pid in children {
        assert!(
            running(pid),
            "child {pid} is not running:\n{}",
            demo.stdout()
        );
    }
    (demo, children)
}

/// SIGHUP to the demo's group (a terminal or an ssh session closing) is an interruption like
/// Ctrl-C: both processes stop with their outputs, the demo writes its summary (marked) and
/// exits 130, and no child is left running.
#[test]
fn sighup_to_the_demos_process_group_writes_the_summary_and_exits_130() {
    let _one = one_at_a_time();
    default_sighup();
    let test = "demo-sighup-group";
    let dir = scratch_dir(test);
    let out = dir.join("run.json");
    let (mut demo, children) = running_demo(test, &out, &dir);
    interrupted_demo(&mut demo, libc::SIGHUP, &out);
    // The processes' own outputs were written too: they stopped as on SIGINT.
    for side in ["run.plant.json", "run.controller.json"] {
        assert!(dir.join(side).is_file(), "{side} missing");
    }
    for pid in children {
        assert!(!running(pid), "child {pid} outlived the demo");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// SIGKILL to the demo alone (it cannot stop its children): they get SIGTERM as it dies
/// (PR_SET_PDEATHSIG) and end within seconds, instead of running on with parent 1.
#[test]
fn the_children_of_a_killed_demo_do_not_outlive_it() {
    let _one = one_at_a_time();
    let test = "demo-sigkill";
    let dir = scratch_dir(test);
    let out = dir.join("run.json");
    let (mut demo, children) = running_demo(test, &out, &dir);
    demo.signal(libc::SIGKILL);
    let s = demo.wait(LONG);
    assert_eq!(s.signal(), Some(libc::SIGKILL), "{s}");
    assert!(
        wait_for(Duration::from_secs(10), || children
            .iter()
            .all(|&pid| !running(pid))),
        "children still running 10 s after the demo was killed: {:?}",
        children.map(|pid| (pid, running(pid)))
    );
    let _ = std::fs::remove_dir_all(&dir);
}
