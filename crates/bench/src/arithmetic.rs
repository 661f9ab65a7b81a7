//! `rewardmux bench arithmetic`: what the reproducible arithmetics cost, network by network. libtorch
//! reads its code-path switches once per process, so each mode is measured by `bench updates` in a child
//! process of its own: native, portable, compatible, then again, each row's median over its mode's rounds.

use std::io::Write;

use rewardmux_learn::arithmetic::{Arithmetic, MODE_VARIABLE, cpu_kind};
use rewardmux_learn::metrics::Spread;
use serde::{Deserialize, Serialize};

use crate::Result;

/// Child processes per mode, alternated so that a slow spell of the machine hits both alike.
const ROUNDS: usize = 2;

#[derive(Deserialize)]
struct UpdateRate {
    name: String,
    updates_per_s: f64,
}

/// One row: a network and strategy in the three modes.
#[derive(Serialize)]
struct ArithmeticRow {
    name: String,
    native_per_s: f64,
    portable_per_s: f64,
    compatible_per_s: f64,
    /// Portable time per update over native.
    portable_cost: f64,
    /// Compatible time per update over native.
    compatible_cost: f64,
}

/// The modes measured, in the order of their columns.
const MODES: [Arithmetic; 3] = [Arithmetic::Native, Arithmetic::Portable, Arithmetic::Compatible];

/// `bench updates --json` in a child process with `mode`'s switches and no others.
fn rates_in(mode: Arithmetic, seconds: f64) -> Result<Vec<UpdateRate>> {
    let mut child = std::process::Command::new(std::env::current_exe()?);
    child.args(["bench", "updates", "--json", "--seconds", &seconds.to_string()]);
    for (name, _) in Arithmetic::Portable.switches() {
        child.env_remove(name);
    }
    let mode_name = mode.name();
    let output = child.env(MODE_VARIABLE, mode_name).output().map_err(|e| format!("running bench updates: {e}"))?;
    if !output.status.success() {
        return Err(format!("bench updates ({mode_name}) failed: {}", String::from_utf8_lossy(&output.stderr)).into());
    }
    Ok(serde_json::from_slice(&output.stdout)?)
}

/// Updates per second of every `bench updates` row in native, portable and compatible arithmetic;
/// `seconds` per row and child process.
pub fn arithmetic(seconds: f64, json: bool, out: &mut impl Write) -> Result<()> {
    let mut rounds: [Vec<Vec<UpdateRate>>; 3] = Default::default();
    for _ in 0..ROUNDS {
        for (mode, rates) in MODES.iter().zip(&mut rounds) {
            rates.push(rates_in(*mode, seconds)?);
        }
    }
    let rate = |mode: usize, row: usize| {
        let values: Vec<f64> = rounds[mode].iter().map(|r| r[row].updates_per_s).collect();
        Spread::of(&values).map_or(f64::NAN, |s| s.median)
    };
    let rows: Vec<ArithmeticRow> = (0..rounds[0][0].len())
        .map(|row| {
            let (n, p, c) = (rate(0, row), rate(1, row), rate(2, row));
            ArithmeticRow {
                name: rounds[0][0][row].name.clone(),
                native_per_s: n,
                portable_per_s: p,
                compatible_per_s: c,
                portable_cost: n / p,
                compatible_cost: n / c,
            }
        })
        .collect();
    if json {
        writeln!(out, "{}", serde_json::to_string(&rows)?)?;
        return Ok(());
    }
    writeln!(out, "{} · one libtorch thread · batch 64 · median of {ROUNDS} processes per mode\n", cpu_kind())?;
    writeln!(out, "| agent, strategy | native updates/s | portable | compatible | portable cost | compatible cost |")?;
    writeln!(out, "|---|---:|---:|---:|---:|---:|")?;
    for r in &rows {
        writeln!(
            out,
            "| {} | {:.0} | {:.0} | {:.0} | {:.2}× | {:.2}× |",
            r.name, r.native_per_s, r.portable_per_s, r.compatible_per_s, r.portable_cost, r.compatible_cost
        )?;
    }
    Ok(())
}
