//! What a new lab user met on the command line (issue 10): warnings on a fit
//! not to be trusted and `--strict`, help on every flag, a simulation without
//! a start refused, a closed pipe, numbers without arithmetic noise.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use super::{stickslip, workspace_root, TempFile};

fn meta_with_mass(factor: f64) -> TempFile {
    let text = std::fs::read_to_string(workspace_root().join("examples/meta-rig.json")).unwrap();
    let mut meta: serde_json::Value = serde_json::from_str(&text).unwrap();
    meta["mass_kg"] = serde_json::json!(meta["mass_kg"].as_f64().unwrap() * factor);
    TempFile::new(&format!("mass-{factor}.json"), &meta.to_string())
}

fn fit(meta: &str, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "fit",
        "--trace",
        "examples/trace-rig-8hz.csv",
        "--meta",
        meta,
        "--sticking-limits",
        "examples/table-3-1.csv",
        "--seed",
        "1",
    ];
    args.extend_from_slice(extra);
    stickslip(&args)
}

#[test]
fn a_fit_with_the_wrong_mass_warns_and_strict_fails() {
    let meta = meta_with_mass(2.0);
    let out = fit(meta.path(), &["--json"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("warning: [poor_fit] reduced chi-square"),
        "{stderr}"
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        doc["warnings"][0]["code"], "poor_fit",
        "{}",
        doc["warnings"]
    );
    let out = fit(meta.path(), &["--strict"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--strict"));
    // The example itself is clean, and --strict passes on it.
    let out = fit("examples/meta-rig.json", &["--strict"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!String::from_utf8_lossy(&out.stderr).contains("warning"));
}

#[test]
fn time_in_milliseconds_is_named() {
    let text =
        std::fs::read_to_string(workspace_root().join("examples/trace-rig-8hz.csv")).unwrap();
    let mut ms = String::from("t,x,u\n");
    for line in text.lines().skip(1) {
        let mut f = line.split(',');
        let t: f64 = f.next().unwrap().parse().unwrap();
        ms.push_str(&format!(
            "{},{},{}\n",
            t * 1000.0,
            f.next().unwrap(),
            f.next().unwrap()
        ));
    }
    let trace = TempFile::new("ms.csv", &ms);
    let out = stickslip(&[
        "analyze",
        "--trace",
        trace.path(),
        "--meta",
        "examples/meta-rig.json",
    ]);
    // A 240 s trace read in milliseconds spans 2.4e5 s, beyond the work a
    // fit may simulate: refused, saying why (a shorter one gets the
    // `log_interval_long` warning instead; see the warnings' unit tests).
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("logged every 125 s: is the time column in milliseconds?"),
        "{stderr}"
    );
}

#[test]
fn every_flag_has_help() {
    use clap::CommandFactory;
    fn walk(cmd: &clap::Command, path: &str, missing: &mut Vec<String>) {
        for arg in cmd.get_arguments() {
            let id = arg.get_id().as_str();
            if id != "help" && id != "version" && arg.get_help().is_none() {
                missing.push(format!("{path} --{id}"));
            }
        }
        for sub in cmd.get_subcommands() {
            walk(sub, &format!("{path} {}", sub.get_name()), missing);
        }
    }
    let mut missing = Vec::new();
    walk(
        &stickslip_server::config::Cli::command(),
        "stickslip",
        &mut missing,
    );
    assert!(missing.is_empty(), "flags without help: {missing:?}");
}

#[test]
fn simulate_needs_a_start_and_ends_quietly_on_a_closed_pipe() {
    let out = stickslip(&[
        "simulate",
        "--model",
        "examples/model-table-4-11.json",
        "--meta",
        "examples/meta-rig.json",
        "--duration",
        "10",
    ]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("no `initial_state`"), "{stderr}");

    // `stickslip simulate | head -1`: far more than a pipe holds, then the reader goes.
    let mut child = Command::new(env!("CARGO_BIN_EXE_stickslip"))
        .args([
            "simulate",
            "--model",
            "examples/model-table-4-11.json",
            "--meta",
            "examples/meta-table-4-10.json",
            "--duration",
            "600",
        ])
        .current_dir(workspace_root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    assert_eq!(first, "t,x,v,u,friction\n");
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{:?}", out.status);
    assert_eq!(String::from_utf8_lossy(&out.stderr), "");
}

#[test]
fn simulated_numbers_carry_no_arithmetic_noise() {
    let out = stickslip(&[
        "simulate",
        "--model",
        "examples/model-table-4-11.json",
        "--meta",
        "examples/meta-table-4-10.json",
        "--duration",
        "60",
    ]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    for line in text.lines().skip(1) {
        assert!(
            !line.contains("000000000") && !line.contains("999999999"),
            "{line}"
        );
        let t = line.split(',').next().unwrap();
        assert!(t.len() <= 7, "{line}");
    }
    assert!(text.contains("\n9.995,"), "sample times on the 5 ms grid");
}
