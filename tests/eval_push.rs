//! `amber eval push` end to end (issue "One pipeline", Table II): the MPC + HZD reference at
//! 0.5 s horizon and the HZD + PD controller walk in MuJoCo from the shipped library's 0.5 m/s
//! gait, with no push and with a push far beyond anything they survive; the CSVs say so, the
//! walking speed before the push is the command's, and the Fig. 5 plots exist.

use std::path::PathBuf;
use std::process::Command;

fn out_dir() -> PathBuf {
    std::env::temp_dir().join(format!("amber-eval-push-{}", std::process::id()))
}

/// CSV rows as field lists (fields in double quotes may hold commas).
fn rows(text: &str) -> Vec<Vec<String>> {
    let split = |line: &str| {
        let (mut fields, mut cur, mut quoted) = (Vec::new(), String::new(), false);
        for c in line.chars() {
            match c {
                '"' => quoted = !quoted,
                ',' if !quoted => fields.push(std::mem::take(&mut cur)),
                c => cur.push(c),
            }
        }
        fields.push(cur);
        fields
    };
    text.lines().skip(1).map(split).collect()
}

#[test]
fn push_evaluation_reports_survived_and_failed_pushes_with_csv_and_plots() {
    let out = out_dir();
    let o = Command::new(env!("CARGO_BIN_EXE_amber"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["eval", "push", "--controllers", "hzd,hzd-pd", "--horizons", "0.5", "--forces", "0,200"])
        .args(["--push-at", "3", "--watch", "3", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("MPC + HZD reference") && stdout.contains("HZD + PD"), "{stdout}");

    let table = rows(&std::fs::read_to_string(out.join("table2.csv")).unwrap());
    assert_eq!(table.len(), 2, "{table:?}");
    for r in &table {
        // controller, horizon, max force, first failed force, failure, ...
        assert_eq!(r[2], "0", "largest force survived: 0 N of {{0, 200}}: {r:?}");
        assert_eq!(r[3], "200", "200 N must knock it over: {r:?}");
        assert!(r[4].contains("fell") || r[4].contains("fault"), "{r:?}");
    }
    assert_eq!(table[0][0], "hzd");
    assert_eq!(table[0][1], "0.5");
    assert_eq!(table[1][0], "hzd_pd");

    let trials = rows(&std::fs::read_to_string(out.join("trials.csv")).unwrap());
    assert_eq!(trials.len(), 4, "{trials:?}");
    for t in &trials {
        let (force, survived, speed, steps): (f64, bool, f64, usize) =
            (t[2].parse().unwrap(), t[3].parse().unwrap(), t[5].parse().unwrap(), t[6].parse().unwrap());
        assert_eq!(survived, force == 0.0, "{t:?}");
        // Walking before the push within 10 % of the gait's speed.
        assert!((speed - 0.5).abs() < 0.05, "speed before the push {speed}: {t:?}");
        assert!(steps >= 4, "{t:?}");
    }
    for f in ["fig5_hzd_0.5s.svg", "fig5_hzd_0.5s_fail.svg", "fig5_hzd_pd.svg", "walk_hzd_pd.svg", "table2.svg"] {
        let svg = std::fs::read_to_string(out.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(svg.starts_with("<svg") && svg.contains("</svg>"), "{f}");
    }
    std::fs::remove_dir_all(&out).unwrap();
}
