//! The learning-curve PNG of a run folder: the return of every episode and its 50-episode moving average.

use std::path::Path;
use std::sync::OnceLock;

use anyhow::{Context, Result, bail};
use plotters::prelude::*;
use rewardmux_learn::metrics::{CONVERGENCE_WINDOW, moving_average};

/// Debian's `fonts-dejavu-core` (in the base image); without it the figure is drawn without text.
const FONT_FILE: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// Registers the font once; whether text can be drawn.
fn have_font() -> bool {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    *REGISTERED.get_or_init(|| match std::fs::read(FONT_FILE) {
        // plotters keeps the font for the life of the process, so the bytes are leaked once.
        Ok(bytes) => {
            plotters::style::register_font("sans-serif", FontStyle::Normal, Box::leak(bytes.into_boxed_slice())).is_ok()
        }
        Err(_) => false,
    })
}

/// Reads the `env_return` column of an `episodes.csv` (the trainer's or the learner's).
pub fn read_returns(csv: &Path) -> Result<Vec<f64>> {
    let text = std::fs::read_to_string(csv).with_context(|| format!("reading {}", csv.display()))?;
    let mut lines = text.lines();
    let header = lines.next().with_context(|| format!("{} is empty", csv.display()))?;
    let Some(column) = header.split(',').position(|h| h == "env_return") else {
        bail!("{} has no env_return column", csv.display());
    };
    lines
        .enumerate()
        .map(|(i, line)| {
            line.split(',')
                .nth(column)
                .and_then(|v| v.parse().ok())
                .with_context(|| format!("{} line {}: no return", csv.display(), i + 2))
        })
        .collect()
}

/// Draws `returns` (grey) and their moving average (blue) into a `width × height` PNG at `out`.
pub fn learning_curve(returns: &[f64], title: &str, out: &Path, (width, height): (u32, u32)) -> Result<()> {
    let root = BitMapBackend::new(out, (width, height)).into_drawing_area();
    root.fill(&WHITE)?;
    let (lo, hi) = returns.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &r| (l.min(r), h.max(r)));
    let (lo, hi) = if lo.is_finite() { (lo, if hi > lo { hi } else { lo + 1.0 }) } else { (0.0, 1.0) };
    let episodes = returns.len().max(2) as f64;
    let text = have_font();
    let mut builder = ChartBuilder::on(&root);
    builder.margin(12);
    if text {
        builder.caption(title, ("sans-serif", 20)).x_label_area_size(36).y_label_area_size(56);
    }
    let mut chart = builder.build_cartesian_2d(1.0..episodes, lo..hi)?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc("episode").y_desc("return (environment reward)");
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw()?;
    let grey = RGBColor(170, 170, 170);
    chart.draw_series(LineSeries::new(returns.iter().enumerate().map(|(i, &r)| (i as f64 + 1.0, r)), grey))?;
    let ma = moving_average(returns, CONVERGENCE_WINDOW);
    let blue = RGBColor(31, 119, 180);
    chart.draw_series(LineSeries::new(
        ma.iter().enumerate().map(|(k, &v)| ((k + CONVERGENCE_WINDOW) as f64, v)),
        blue.stroke_width(2),
    ))?;
    root.present()?;
    Ok(())
}

/// Writes `learning-curve.png` into a run folder from its `episodes.csv`.
pub fn run_folder_curve(dir: &Path, title: &str) -> Result<std::path::PathBuf> {
    let returns = read_returns(&dir.join("episodes.csv"))?;
    let out = dir.join("learning-curve.png");
    learning_curve(&returns, title, &out, (900, 500))?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_a_tiny_run_to_a_non_blank_png_of_the_right_size() {
        let dir = tempfile::tempdir().unwrap();
        let csv: String = std::iter::once("episode,env_steps,env_return,length".to_owned())
            .chain((1..=80).map(|e| format!("{e},{},{},{}", e * 20, 10 + e * 3, 10 + e * 3)))
            .collect::<Vec<_>>()
            .join("\n");
        std::fs::write(dir.path().join("episodes.csv"), csv).unwrap();
        assert_eq!(read_returns(&dir.path().join("episodes.csv")).unwrap()[79], 250.0);
        let png = run_folder_curve(dir.path(), "test").unwrap();
        let bytes = std::fs::read(&png).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        // IHDR: width and height, big-endian, at bytes 16..24.
        assert_eq!(u32::from_be_bytes(bytes[16..20].try_into().unwrap()), 900);
        assert_eq!(u32::from_be_bytes(bytes[20..24].try_into().unwrap()), 500);
        let image = image::open(&png).unwrap().to_rgb8();
        let coloured = image.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        let blue = image.pixels().filter(|p| p.0 == [31, 119, 180]).count();
        assert!(coloured > 2000 && blue > 100, "coloured {coloured}, blue {blue}");
    }
}
