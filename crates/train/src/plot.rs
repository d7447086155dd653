//! The run's curves as a PNG (plotters, with a bundled font so no system font is needed):
//! training and validation loss per epoch (log scale) with each term of the training loss, and
//! validation accuracy.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use crate::EpochLog;

const W: u32 = 1100;
const H: u32 = 420;

/// Registers the bundled font as plotters' `sans-serif` (once): every chart of the project
/// draws with it, so no system font is needed.
pub fn fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // Registering cannot fail for a valid TTF; the bundled one is.
        let _ = register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    });
}

/// Draws `log` into an rgb8 buffer of W × H.
fn draw(log: &[EpochLog], title: &str) -> Result<Vec<u8>, String> {
    fonts();
    let mut buf = vec![255u8; (W * H * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (W, H)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let root = root.titled(title, ("sans-serif", 20)).map_err(|e| e.to_string())?;
        let (left, right) = root.split_horizontally(W / 2);
        let epochs = log.len().max(1) as f64;
        let losses: Vec<f64> = log
            .iter()
            .flat_map(|l| [l.train_loss, l.val_loss].into_iter().chain(l.terms.iter().map(|(_, v)| *v)))
            .filter(|v| *v > 0.0)
            .collect();
        let lo = losses.iter().copied().fold(f64::INFINITY, f64::min).min(1.0) * 0.8;
        let hi = losses.iter().copied().fold(0.0, f64::max).max(lo * 10.0) * 1.25;
        let mut chart = ChartBuilder::on(&left)
            .caption("loss", ("sans-serif", 16))
            .margin(12)
            .x_label_area_size(32)
            .y_label_area_size(56)
            .build_cartesian_2d(0.5f64..epochs + 0.5, (lo..hi).log_scale())
            .map_err(|e| e.to_string())?;
        chart.configure_mesh().x_desc("epoch").draw().map_err(|e| e.to_string())?;
        let series = |f: fn(&EpochLog) -> f64| log.iter().map(move |l| (l.epoch as f64, f(l))).filter(|p| p.1 > 0.0);
        chart
            .draw_series(LineSeries::new(series(|l| l.train_loss), BLUE.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label("training")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLUE));
        chart
            .draw_series(LineSeries::new(series(|l| l.val_loss), RED.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label("validation")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RED));
        // Each term of the training loss, thin: which part of the total moves and which does not.
        let names: Vec<&str> = log.first().map_or(Vec::new(), |l| l.terms.iter().map(|(n, _)| n.as_str()).collect());
        if names.len() > 1 {
            for (i, name) in names.iter().enumerate() {
                let colour = Palette99::pick(i + 2).mix(0.9);
                let points =
                    log.iter().filter_map(move |l| Some((l.epoch as f64, l.terms.get(i)?.1))).filter(|p| p.1 > 0.0);
                chart
                    .draw_series(LineSeries::new(points, colour.stroke_width(1)))
                    .map_err(|e| e.to_string())?
                    .label(format!("training: {name}"))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour));
            }
        }
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE)
            .draw()
            .map_err(|e| e.to_string())?;
        let mut acc = ChartBuilder::on(&right)
            .caption("validation accuracy (rectangle metric, top-1)", ("sans-serif", 16))
            .margin(12)
            .x_label_area_size(32)
            .y_label_area_size(48)
            .build_cartesian_2d(0.5f64..epochs + 0.5, 0f64..100f64)
            .map_err(|e| e.to_string())?;
        acc.configure_mesh().x_desc("epoch").y_desc("%").draw().map_err(|e| e.to_string())?;
        let points: Vec<(f64, f64)> =
            log.iter().filter_map(|l| Some((l.epoch as f64, 100.0 * l.val_accuracy?))).collect();
        if points.is_empty() {
            // The background step has no grasp output to score: say so rather than leave a blank.
            let style = ("sans-serif", 15).into_font().color(&BLACK.mix(0.6));
            acc.draw_series(std::iter::once(Text::new(
                "no grasp output in this step",
                (epochs * 0.3 + 0.5, 52.0),
                style,
            )))
            .map_err(|e| e.to_string())?;
        }
        acc.draw_series(LineSeries::new(points.clone(), GREEN.stroke_width(2))).map_err(|e| e.to_string())?;
        acc.draw_series(points.iter().map(|&p| Circle::new(p, 3, GREEN.filled()))).map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(buf)
}

/// Writes the curves of `log` to `path` (PNG).
pub fn write(log: &[EpochLog], title: &str, path: &Path) -> Result<(), String> {
    let buf = draw(log, title)?;
    ugrasp_data::codec::write_rgb8(path, W as usize, H as usize, &buf)
}
