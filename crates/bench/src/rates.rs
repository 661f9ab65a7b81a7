//! Timing shared by the benchmarks: rows measured in turn, round after round, each reporting its
//! median rate.

use std::io::Write;
use std::time::{Duration, Instant};

use rand::Rng;
use rewardmux_envs::Space;
use serde::Serialize;

use crate::Result;

/// One measured row.
#[derive(Serialize)]
pub(crate) struct Row {
    pub(crate) name: String,
    pub(crate) steps_per_s: f64,
}

/// Valid random actions, drawn before timing so the loop measures stepping only.
pub(crate) fn random_actions(space: &Space, count: usize, rng: &mut impl Rng) -> Vec<Vec<f32>> {
    (0..count)
        .map(|_| match space {
            Space::Discrete { n } => vec![rng.random_range(0..*n) as f32],
            Space::Box { low, high } => low.iter().zip(high).map(|(&l, &h)| rng.random_range(l..=h)).collect(),
        })
        .collect()
}

/// Rounds per benchmark: rows are timed in turn, round after round, and each row reports its median
/// rate, so a slow spell on the machine hits every row alike instead of one.
pub(crate) const ROUNDS: usize = 5;

/// A row to measure: its name and one call (which does `per_call` units of work).
pub(crate) struct Case<'a> {
    pub(crate) name: String,
    pub(crate) per_call: u64,
    pub(crate) call: Box<dyn FnMut() + 'a>,
}

/// Times every case for `seconds / ROUNDS` per round (so `seconds` in all), interleaved, after one
/// warm-up call each; returns the median units per second of each case.
pub(crate) fn median_rates(cases: Vec<Case<'_>>, seconds: f64) -> Vec<Row> {
    let slice = Duration::from_secs_f64(seconds / ROUNDS as f64);
    let mut cases = cases;
    let mut rates = vec![Vec::with_capacity(ROUNDS); cases.len()];
    for case in &mut cases {
        (case.call)();
    }
    for _ in 0..ROUNDS {
        for (case, rates) in cases.iter_mut().zip(&mut rates) {
            let start = Instant::now();
            let mut calls = 0u64;
            while start.elapsed() < slice {
                (case.call)();
                calls += 1;
            }
            rates.push((calls * case.per_call) as f64 / start.elapsed().as_secs_f64());
        }
    }
    cases
        .into_iter()
        .zip(rates)
        .map(|(case, mut r)| {
            r.sort_by(f64::total_cmp);
            Row { name: case.name, steps_per_s: r[ROUNDS / 2] }
        })
        .collect()
}

/// Rows as one JSON list, or as a two-column Markdown table under `header` ("name | unit").
pub(crate) fn write_rows(rows: &[Row], json: bool, header: &str, out: &mut impl Write) -> Result<()> {
    if json {
        writeln!(out, "{}", serde_json::to_string(rows)?)?;
    } else {
        writeln!(out, "| {header} |\n|---|---:|")?;
        for row in rows {
            writeln!(out, "| {} | {:.0} |", row.name, row.steps_per_s)?;
        }
    }
    Ok(())
}
