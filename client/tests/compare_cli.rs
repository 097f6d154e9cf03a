//! `viservo compare-estimators --quick`: writes the CSV and the plots, and reproduces the
//! robust part of Malis's claims (Sec. 5.1-5.2.1): on a planar target HL is far more accurate
//! than EL (whose epipole is undefined), under pure rotation HL beats VP, and under pure
//! translation the refined HL beats the linear one from N = 20.

use std::collections::HashMap;
use std::path::Path;
use std::process::{Command, Output};

/// `viservo compare-estimators ARGS --out DIR`.
fn compare(args: &[&str], dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_viservo"))
        .arg("compare-estimators")
        .args(args)
        .arg("--out")
        .arg(dir)
        .output()
        .expect("run viservo")
}

#[test]
fn quick_comparison_writes_csv_and_plots() {
    let dir = std::env::temp_dir().join(format!("viservo-compare-{}", std::process::id()));
    let out = compare(&["--quick", "--samples", "12", "--seed", "3"], &dir);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("Claims"), "{stdout}");
    // The bounded triple set against all triples, one line per case (the --quick sizes 8, 12,
    // 20, 28 are all <= 28).
    assert_eq!(
        stdout.matches("HL <= HL-all (N <= 28) ").count(),
        5,
        "{stdout}"
    );
    let csv = std::fs::read_to_string(dir.join("compare_estimators.csv")).expect("csv");
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    // (case, n, estimator) -> rotation median
    let mut rot = HashMap::new();
    let mut rows = 0;
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), header.len(), "{line}");
        let n: usize = f[col("n")].parse().unwrap();
        rot.insert(
            (
                f[col("case")].to_string(),
                n,
                f[col("estimator")].to_string(),
            ),
            f[col("rot_median_deg")].parse::<f64>().unwrap(),
        );
        rows += 1;
    }
    assert_eq!(rows, 5 * 4 * 6, "5 cases x 4 sizes x 6 estimators");
    for case in [
        "planar",
        "null-rotation",
        "pure-rotation",
        "pure-translation",
        "generic",
    ] {
        assert!(dir.join(format!("{case}.svg")).exists(), "{case}.svg");
    }
    let get = |case: &str, n: usize, e: &str| rot[&(case.to_string(), n, e.to_string())];
    for n in [8, 12, 20, 28] {
        assert!(
            get("planar", n, "HL") < 0.5 * get("planar", n, "EL"),
            "planar N = {n}"
        );
    }
    for n in [12, 20, 28] {
        assert!(
            get("pure-rotation", n, "HL") < get("pure-rotation", n, "VP"),
            "pure rotation N = {n}"
        );
    }
    // The Sampson refinement (hl/refine.rs) under pure translation, where the linear HL is
    // least accurate. (Against EL the outcome depends on the target at this sample size: on
    // this seed EL still wins at N = 28, 2.9 vs 3.6 deg.)
    for n in [20, 28] {
        assert!(
            get("pure-translation", n, "HL") < get("pure-translation", n, "HL-linear"),
            "pure translation N = {n}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--sizes` beyond the paper's 30 points: the target is drawn with as many points, HL-all
/// (O(N^3)) is not run there (empty cells, no failures counted), and sizes HL cannot take are
/// refused with a message.
#[test]
fn sizes_beyond_thirty_draw_more_points_and_skip_all_triples() {
    let dir = std::env::temp_dir().join(format!("viservo-compare-sizes-{}", std::process::id()));
    let run = |sizes: &str| compare(&["--samples", "3", "--sizes", sizes], &dir);
    let out = run("12,40");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(stdout.contains("of the 40 points leave"), "{stdout}");
    let csv = std::fs::read_to_string(dir.join("compare_estimators.csv")).expect("csv");
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 5 * 2 * 6, "5 cases x 2 sizes x 6 estimators");
    for row in &rows {
        let (n, estimator) = (row[col("n")], row[col("estimator")]);
        let (ok, failures) = (row[col("samples_ok")], row[col("failures")]);
        if estimator == "HL-all" && n == "40" {
            assert_eq!((ok, failures), ("0", "0"), "{row:?}");
        } else if estimator == "HL" {
            assert_eq!(ok, "3", "{row:?}");
        }
    }
    for bad in ["7", "257", "12,x"] {
        let out = run(bad);
        assert!(!out.status.success(), "--sizes {bad} accepted");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The two samples where HL used to fail (`viservo compare-estimators`, generic displacement:
/// seed 1 sample 48 at N = 8, seed 3 sample 52 at N = 9; the noise of a sample does not
/// depend on `--sizes`). There the linear H has no decomposition candidate in front and the
/// F-test against its F = [e]x H, which fits 8-9 points almost exactly by chance, rejected a
/// refined motion with the reference points in front (`hl/refine.rs`): HL now keeps it.
#[test]
fn hl_keeps_the_refined_motion_when_the_linear_h_has_no_candidate_in_front() {
    for (seed, n) in [("1", "8"), ("3", "9")] {
        let dir = std::env::temp_dir().join(format!(
            "viservo-compare-front-{seed}-{}",
            std::process::id()
        ));
        let out = compare(&["--samples", "53", "--seed", seed, "--sizes", n], &dir);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stdout)
        );
        let csv = std::fs::read_to_string(dir.join("compare_estimators.csv")).expect("csv");
        let row = csv
            .lines()
            .find(|l| l.starts_with("generic,") && l.split(',').nth(3) == Some("HL"))
            .expect("generic HL row");
        let failures = row.rsplit(',').next().unwrap();
        assert_eq!(failures, "0", "seed {seed}, N = {n}: {row}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
