//! `viservo-daemon --check-config`: exit 0 and the effective configuration on a valid file,
//! exit 2 with a message naming the field and the file on an invalid one.

use std::path::PathBuf;
use std::process::Command;

fn write(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("viservo-f-cfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

fn check(path: &PathBuf) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_viservo-daemon"))
        .arg("--config")
        .arg(path)
        .arg("--check-config")
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn the_shipped_configuration_is_valid_and_printed() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/daemon.toml");
    let (code, out, err) = check(&path);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("rate_hz = 1000.0"), "{out}");
    assert!(out.contains("[library]"), "{out}");
}

#[test]
fn invalid_configurations_exit_2_naming_field_and_file() {
    let cases = [
        (
            "unknown.toml",
            "[schedule]\nrate_hz = 500.0\nbogus_field = 1\n",
            "bogus_field",
        ),
        ("unknown_section.toml", "[nonsense]\nx = 1\n", "nonsense"),
        (
            "rate0.toml",
            "[schedule]\nrate_hz = 0.0\n",
            "schedule.rate_hz",
        ),
        (
            "budget.toml",
            "[schedule]\nrate_hz = 1000.0\nbudget_us = 2000.0\n",
            "schedule.budget_us",
        ),
        (
            "prio0.toml",
            "[realtime]\npriority = 0\n",
            "realtime.priority",
        ),
        (
            "prio100.toml",
            "[realtime]\npriority = 100\n",
            "realtime.priority",
        ),
        ("type.toml", "[schedule]\nrate_hz = \"fast\"\n", "rate_hz"),
    ];
    for (file, text, field) in cases {
        let path = write(file, text);
        let (code, _, err) = check(&path);
        assert_eq!(code, 2, "{file}: {err}");
        assert!(err.contains(field), "{file}: `{err}` should name `{field}`");
        assert!(err.contains(file), "{file}: `{err}` should name the file");
    }
}

#[test]
fn a_missing_file_exits_2() {
    let (code, _, err) = check(&PathBuf::from("/nonexistent/viservo.toml"));
    assert_eq!(code, 2);
    assert!(err.contains("/nonexistent/viservo.toml"), "{err}");
}
