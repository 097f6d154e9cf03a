//! `viservo bench geometry --json` end to end: every estimator's row at the chosen N, on
//! noise-free and on noisy images (`--noise`), and a clear error for a bad noise level.
//! Checks that the figures are there, never how fast anything is.

use std::process::Command;

use serde_json::Value;

fn bench(extra: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_viservo"))
        .args([
            "bench",
            "geometry",
            "--json",
            "--samples",
            "50",
            "--n",
            "12",
        ])
        .args(extra)
        .output()
        .expect("run viservo bench geometry")
}

#[test]
fn every_estimator_is_timed_with_and_without_noise() {
    for noise in ["0", "1"] {
        let out = bench(&["--noise", noise]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let rows: Value = serde_json::from_slice(&out.stdout).expect("JSON on stdout");
        let rows = rows.as_array().expect("a list");
        for name in [
            "dlt",
            "hl",
            "vp",
            "el",
            "decompose",
            "hl+decompose",
            "auto+decompose",
            "hl+decompose-near",
            "servo-step",
        ] {
            let row = rows
                .iter()
                .find(|r| r["estimator"] == name)
                .unwrap_or_else(|| panic!("no {name} row at noise {noise}: {rows:?}"));
            assert_eq!(row["n"], 12);
            let (median, p99) = (row["median_us"].as_f64(), row["p99_us"].as_f64());
            assert!(median.is_some_and(|m| m > 0.0), "{row}");
            assert!(median <= p99, "{row}");
        }
    }
}

#[test]
fn an_unknown_estimator_is_refused() {
    let out = bench(&["--only", "hl+decompse"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--only must be one of"));
}

#[test]
fn a_negative_noise_is_refused() {
    let out = bench(&["--noise=-1"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--noise"));
}
