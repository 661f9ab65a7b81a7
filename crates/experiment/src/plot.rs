//! Figures drawn with plotters: a run folder's learning curve, an experiment's learning curves (median
//! and interquartile band per strategy) and maps of what a trained selector picks.

use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;
use rewardmux_learn::metrics::{CONVERGENCE_WINDOW, Spread, moving_average};

use crate::{ExperimentError, Result};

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

/// The smallest and largest of `values`, widened to a non-empty range (0..1 without values).
fn value_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
    if lo.is_finite() { (lo, if hi > lo { hi } else { lo + 1.0 }) } else { (0.0, 1.0) }
}

/// A horizontal line across a learning curve: the most an episode can score, or a solved threshold.
pub struct Reference {
    /// Legend text.
    pub label: String,
    /// The return it marks.
    pub value: f64,
}

/// A run folder's learning-curve title (environment, strategy, agent, seed) and reference lines (the
/// most an episode can score where every step can earn the same, and Gymnasium's solved threshold
/// where the run's reward is Gymnasium's).
pub fn curve_labels(config: &rewardmux_actor::RunConfig) -> (String, Vec<Reference>) {
    let agent = toml::Table::try_from(&config.agent).ok().and_then(|t| t.get("kind")?.as_str().map(str::to_owned));
    let title = format!(
        "{} · {} · {} · seed {}",
        config.env.id,
        config.strategy.kind(),
        agent.unwrap_or_default(),
        config.train.seed
    );
    let mut references = Vec::new();
    let Some(scale) = config.env.return_scale() else { return (title, references) };
    if let Some(value) = scale.max_return() {
        references.push(Reference { label: format!("most an episode can score ({} steps)", scale.limit), value });
    }
    if let Some(value) = scale.threshold() {
        let label = if scale.limit_differs() {
            format!("Gymnasium's solved threshold (for {} steps)", scale.spec.max_episode_steps)
        } else {
            "Gymnasium's solved threshold".to_owned()
        };
        references.push(Reference { label, value });
    }
    (title, references)
}

/// Means of `returns[..=k]` for the episodes before the moving average's window fills.
fn expanding_mean(returns: &[f64], window: usize) -> Vec<f64> {
    let mut sum = 0.0;
    returns
        .iter()
        .take(window - 1)
        .enumerate()
        .map(|(k, r)| {
            sum += r;
            sum / (k + 1) as f64
        })
        .collect()
}

/// The curve a figure draws of `returns`, one value per episode: the mean so far before the
/// [`CONVERGENCE_WINDOW`] fills, then the moving average over it, so that a short run is drawn too.
pub fn mean_curve(returns: &[f64]) -> Vec<f64> {
    let mut curve = expanding_mean(returns, CONVERGENCE_WINDOW);
    curve.extend(moving_average(returns, CONVERGENCE_WINDOW));
    curve
}

/// Draws `returns` (grey), their mean so far (light blue) until the moving average (blue) starts, and
/// `references` (dashed), with a legend, into a `width × height` PNG at `out`.
pub fn learning_curve(
    returns: &[f64],
    title: &str,
    references: &[Reference],
    out: &Path,
    (width, height): (u32, u32),
) -> Result<()> {
    let root = BitMapBackend::new(out, (width, height)).into_drawing_area();
    root.fill(&WHITE)?;
    let (lo, hi) = value_range(returns.iter().chain(references.iter().map(|r| &r.value)).copied());
    let margin = 0.04 * (hi - lo);
    let episodes = returns.len().max(2) as u32;
    let text = have_font();
    let mut builder = ChartBuilder::on(&root);
    builder.margin(12);
    if text {
        builder.caption(title, ("sans-serif", 20)).x_label_area_size(36).y_label_area_size(56);
    }
    // Whole episodes on the x axis: integer coordinates give integer ticks.
    let mut chart = builder.build_cartesian_2d(1u32..episodes, (lo - margin)..(hi + margin))?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc("episode").y_desc("return (environment reward)");
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw()?;
    let at = |k: usize| k as u32 + 1;
    let grey = RGBColor(170, 170, 170);
    let series = chart.draw_series(LineSeries::new(returns.iter().enumerate().map(|(k, &r)| (at(k), r)), grey))?;
    series
        .label("episode return (training, with exploration)")
        .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], grey));
    let light = RGBColor(158, 202, 225);
    let early = expanding_mean(returns, CONVERGENCE_WINDOW);
    let series = chart
        .draw_series(LineSeries::new(early.iter().enumerate().map(|(k, &v)| (at(k), v)), light.stroke_width(2)))?;
    series
        .label(format!("mean so far (before {CONVERGENCE_WINDOW} episodes)"))
        .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], light.stroke_width(2)));
    let blue = RGBColor(31, 119, 180);
    let ma = moving_average(returns, CONVERGENCE_WINDOW);
    let points = ma.iter().enumerate().map(|(k, &v)| (at(k + CONVERGENCE_WINDOW - 1), v));
    let series = chart.draw_series(LineSeries::new(points, blue.stroke_width(2)))?;
    series
        .label(format!("{CONVERGENCE_WINDOW}-episode moving average"))
        .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], blue.stroke_width(2)));
    for (reference, colour) in references.iter().zip([RGBColor(44, 160, 44), RGBColor(214, 39, 40)]) {
        let line = [(1, reference.value), (episodes, reference.value)];
        let series = chart.draw_series(DashedLineSeries::new(line, 8, 6, colour.stroke_width(2)))?;
        series
            .label(reference.label.as_str())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], colour.stroke_width(2)));
    }
    if text {
        draw_legend(&mut chart, SeriesLabelPosition::UpperLeft, 0.85)?;
    }
    root.present()?;
    Ok(())
}

/// The legend of `chart`'s labelled series at `position`, framed, on white of `opacity`.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    opacity: f64,
) -> Result<()> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(opacity))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

/// Writes `learning-curve.png` into a run folder of `config` from `returns` (its `episodes.csv`'s, read
/// by the caller, which needs them too).
pub fn run_folder_curve(
    dir: &Path,
    config: &rewardmux_actor::RunConfig,
    returns: &[f64],
) -> Result<std::path::PathBuf> {
    let out = dir.join("learning-curve.png");
    let (title, references) = curve_labels(config);
    learning_curve(returns, &title, &references, &out, (900, 500))?;
    Ok(out)
}

/// One strategy's [`mean_curve`] over seeds: `spreads[k]` is at episode `first_episode + k`.
pub struct CurveBand {
    /// Strategy name (legend).
    pub strategy: String,
    /// Episode of the first value.
    pub first_episode: usize,
    /// Median and quartiles over seeds, per episode.
    pub spreads: Vec<Spread>,
}

/// Tableau's ten colours; strategies keep theirs across panels.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// The palette entry of each registered strategy, in registration order: none grey, sum orange, select
/// blue, asr green, then the rest of the palette.
const STRATEGY_PALETTE: [usize; 10] = [7, 1, 0, 2, 3, 4, 5, 6, 8, 9];

fn strategy_colour(strategy: &str) -> RGBColor {
    let index = rewardmux_learn::strategy::NAMES.iter().position(|s| *s == strategy).unwrap_or(2);
    PALETTE[STRATEGY_PALETTE[index % STRATEGY_PALETTE.len()]]
}

/// Draws one panel per `(title, bands)` (two columns) into a PNG at `out`.
pub fn learning_curve_panels(panels: &[(String, Vec<CurveBand>)], out: &Path) -> Result<()> {
    let columns = panels.len().clamp(1, 2);
    let rows = panels.len().div_ceil(columns).max(1);
    let root = BitMapBackend::new(out, (600 * columns as u32, 420 * rows as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let text = have_font();
    for ((title, bands), area) in panels.iter().zip(root.split_evenly((rows, columns))) {
        let values = bands.iter().flat_map(|b| b.spreads.iter().flat_map(|s| [s.q1, s.q3]));
        let (lo, hi) = value_range(values);
        let last = bands.iter().map(|b| b.first_episode + b.spreads.len()).max().unwrap_or(2) as f64;
        let mut builder = ChartBuilder::on(&area);
        builder.margin(14);
        if text {
            builder.caption(title, ("sans-serif", 20)).x_label_area_size(36).y_label_area_size(60);
        }
        let margin = 0.05 * (hi - lo);
        let mut chart = builder.build_cartesian_2d(1.0..last, (lo - margin)..(hi + margin))?;
        let mut mesh = chart.configure_mesh();
        let whole = |x: &f64| format!("{x:.0}");
        if text {
            mesh.x_desc("episode").x_label_formatter(&whole);
            mesh.y_desc(format!("return, {CONVERGENCE_WINDOW}-episode average (mean so far before)"));
        } else {
            mesh.x_labels(0).y_labels(0);
        }
        mesh.draw()?;
        for band in bands {
            let colour = strategy_colour(&band.strategy);
            let x = |k: usize| (band.first_episode + k) as f64;
            let upper = band.spreads.iter().enumerate().map(|(k, s)| (x(k), s.q3));
            let lower = band.spreads.iter().enumerate().rev().map(|(k, s)| (x(k), s.q1));
            chart
                .draw_series(std::iter::once(Polygon::new(upper.chain(lower).collect::<Vec<_>>(), colour.mix(0.2))))?;
            // Thin while the window fills (a mean of fewer episodes), as the run folder's figure does.
            let filled = CONVERGENCE_WINDOW.saturating_sub(band.first_episode).min(band.spreads.len());
            let median: Vec<_> = band.spreads.iter().enumerate().map(|(k, s)| (x(k), s.median)).collect();
            chart.draw_series(LineSeries::new(
                median[..(filled + 1).min(median.len())].to_vec(),
                colour.stroke_width(1),
            ))?;
            let series = chart.draw_series(LineSeries::new(median[filled..].to_vec(), colour.stroke_width(2)))?;
            if text {
                series
                    .label(band.strategy.as_str())
                    .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], colour.stroke_width(2)));
            }
        }
        if text && !bands.is_empty() {
            draw_legend(&mut chart, SeriesLabelPosition::LowerRight, 0.8)?;
        }
    }
    root.present()?;
    Ok(())
}

/// A trained selector's choice over a square grid of states.
pub struct SelectorMap {
    /// The run's seed (panel title).
    pub seed: u64,
    /// Signal names, in the selector's output order.
    pub signals: Vec<String>,
    /// Horizontal axis.
    pub x_label: &'static str,
    /// Vertical axis.
    pub y_label: &'static str,
    /// What the rest of the state is held at.
    pub fixed: &'static str,
    /// Horizontal range.
    pub x_range: (f64, f64),
    /// Vertical range.
    pub y_range: (f64, f64),
    /// Grid cells per side.
    pub cells: usize,
    /// Chosen signal per cell, row by row from the bottom (`cells × cells`).
    pub choices: Vec<usize>,
    /// The signal of the larger |ΔΦ| at the same states (`None` where two share it): the size rule,
    /// the map's null.
    pub size_rule: Vec<Option<usize>>,
    /// Named parts of the grid the report gives shares for separately, with the cells in each.
    pub regions: Vec<(&'static str, Vec<usize>)>,
}

/// Draws one panel per map, each cell coloured by the chosen signal, with a legend row, into `out`.
pub fn selector_map_figure(maps: &[SelectorMap], title: &str, out: &Path) -> Result<()> {
    let Some(first) = maps.first() else { return Err(ExperimentError::Draw("no selector maps to draw".into())) };
    let text = have_font();
    let legend_height = if text { 40 } else { 0 };
    let root = BitMapBackend::new(out, (360 * maps.len() as u32, 380 + legend_height)).into_drawing_area();
    root.fill(&WHITE)?;
    let (panels_area, legend_area) = root.split_vertically(380);
    for (map, area) in maps.iter().zip(panels_area.split_evenly((1, maps.len()))) {
        let mut builder = ChartBuilder::on(&area);
        builder.margin(10);
        if text {
            builder
                .caption(format!("{title}, seed {}", map.seed), ("sans-serif", 16))
                .x_label_area_size(34)
                .y_label_area_size(52);
        }
        let ((x0, x1), (y0, y1)) = (map.x_range, map.y_range);
        let mut chart = builder.build_cartesian_2d(x0..x1, y0..y1)?;
        let (dx, dy) = ((x1 - x0) / map.cells as f64, (y1 - y0) / map.cells as f64);
        chart.draw_series(map.choices.iter().enumerate().map(|(k, &choice)| {
            let (i, j) = ((k % map.cells) as f64, (k / map.cells) as f64);
            let corner = (x0 + i * dx, y0 + j * dy);
            Rectangle::new([corner, (corner.0 + dx, corner.1 + dy)], PALETTE[choice % PALETTE.len()].filled())
        }))?;
        let mut mesh = chart.configure_mesh();
        mesh.disable_mesh();
        if text {
            mesh.x_desc(map.x_label).y_desc(map.y_label).x_labels(5).y_labels(5);
        } else {
            mesh.x_labels(0).y_labels(0);
        }
        mesh.draw()?;
    }
    if text {
        for (k, name) in first.signals.iter().enumerate() {
            let x = 20 + 200 * k as i32;
            legend_area.draw(&Rectangle::new([(x, 12), (x + 16, 28)], PALETTE[k % PALETTE.len()].filled()))?;
            legend_area.draw(&Text::new(name.as_str(), (x + 22, 12), ("sans-serif", 16)))?;
        }
    }
    root.present()?;
    Ok(())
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
        let returns = rewardmux_learn::run_dir::read_returns(&dir.path().join("episodes.csv")).unwrap();
        assert_eq!(returns[79], 250.0);
        let config =
            rewardmux_actor::RunConfig::from_toml("[env]\nid = \"CartPole-v1\"\n[agent]\nkind = \"dqn\"\n").unwrap();
        let png = run_folder_curve(dir.path(), &config, &returns).unwrap();
        let bytes = std::fs::read(&png).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        // IHDR: width and height, big-endian, at bytes 16..24.
        assert_eq!(u32::from_be_bytes(bytes[16..20].try_into().unwrap()), 900);
        assert_eq!(u32::from_be_bytes(bytes[20..24].try_into().unwrap()), 500);
        let image = image::open(&png).unwrap().to_rgb8();
        let coloured = image.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        let count = |rgb: [u8; 3]| image.pixels().filter(|p| p.0 == rgb).count();
        let (blue, light) = (count([31, 119, 180]), count([158, 202, 225]));
        assert!(coloured > 2000 && blue > 100 && light > 50, "coloured {coloured}, blue {blue}, light {light}");
        // CartPole-v1 at Gymnasium's 500 steps: the most an episode can score and the solved threshold.
        let references = curve_labels(&config).1;
        assert_eq!(references.iter().map(|r| r.value).collect::<Vec<_>>(), [500.0, 475.0]);
        assert!(count([44, 160, 44]) > 200 && count([214, 39, 40]) > 200, "both dashed lines drawn");
    }
}
