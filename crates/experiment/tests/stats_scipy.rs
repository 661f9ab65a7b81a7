//! `rewardmux_experiment::stats` against SciPy's exact values on fixed cases
//! (`scripts/stats/make_fixtures.py` wrote `tests/fixtures/stats.json`).

use rewardmux_experiment::stats::{hodges_lehmann, sign_test, wilcoxon};

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * b.abs().max(1e-12)
}

#[test]
fn exact_tests_and_hodges_lehmann_agree_with_scipy() {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/stats.json")).unwrap();
    let fixture: serde_json::Value = serde_json::from_str(&text).unwrap();
    let cases = fixture["cases"].as_array().unwrap();
    assert!(cases.len() >= 6);
    for case in cases {
        let name = case["name"].as_str().unwrap();
        let d: Vec<f64> = case["differences"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        let w = wilcoxon(&d).unwrap();
        assert!(close(w.p, case["wilcoxon_p"].as_f64().unwrap()), "{name}: wilcoxon {w:?} vs {case}");
        assert_eq!(w.w_plus, case["w_plus"].as_f64().unwrap(), "{name}");
        assert!(close(sign_test(&d).2, case["sign_p"].as_f64().unwrap()), "{name}: sign test");
        let hl = hodges_lehmann(&d, 0.95).unwrap();
        assert!(close(hl.estimate, case["hl_estimate"].as_f64().unwrap()), "{name}: {hl:?}");
        let expected = case["hl_interval"].as_array().map(|v| (v[0].as_f64().unwrap(), v[1].as_f64().unwrap()));
        match (hl.interval, expected) {
            (Some((lo, hi)), Some((e_lo, e_hi))) => {
                assert!((lo - e_lo).abs() < 1e-9 && (hi - e_hi).abs() < 1e-9, "{name}: {hl:?} vs {expected:?}")
            }
            (None, None) => {}
            other => panic!("{name}: interval {other:?}"),
        }
    }
}
