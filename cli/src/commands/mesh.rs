//! `ugrasp mesh FILE`: whether the world takes a mesh file, what it makes of it, and a picture.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use serde::Serialize;
use ugrasp_sim::mesh::{MeshModel, MeshSpec};

/// Check a mesh file (OBJ or STL) as the world would load it: size, volume, convex pieces.
#[derive(Debug, Args)]
pub struct MeshArgs {
    /// The OBJ or STL file.
    pub file: PathBuf,
    /// Metres per file unit (0.001 for millimetres).
    #[arg(long, default_value_t = 1.0)]
    pub scale: f64,
    /// The file's up axis: z or y.
    #[arg(long, default_value = "z")]
    pub up: String,
    /// Write a PNG of the object on the table, from above and from the side, each convex piece
    /// in its own shade.
    #[arg(long)]
    pub preview: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct MeshReport<'a> {
    name: &'a str,
    file: String,
    triangles: usize,
    size_mm: [f64; 3],
    volume_cm3: f64,
    convex_pieces: usize,
    coverage: f64,
    excess: f64,
}

impl MeshArgs {
    /// Loads the file and reports on it; a refused file is an error naming the file and reason.
    pub fn execute(self) -> anyhow::Result<()> {
        let spec = MeshSpec { scale: self.scale, up: self.up.clone(), ..MeshSpec::of(&self.file) };
        let model = MeshModel::load(&spec, std::path::Path::new("")).map_err(anyhow::Error::msg)?;
        let report = MeshReport {
            name: &model.name,
            file: model.file.display().to_string(),
            triangles: model.triangles,
            size_mm: model.size_m.map(|s| s * 1e3),
            volume_cm3: model.volume_m3 * 1e6,
            convex_pieces: model.parts.len(),
            coverage: model.coverage,
            excess: model.excess,
        };
        if self.json {
            println!("{}", serde_json::to_string_pretty(&report)?);
        } else {
            let [x, y, z] = report.size_mm;
            println!("{}: `{}`, {} triangles, closed", report.file, report.name, report.triangles);
            println!("  size {x:.1} × {y:.1} × {z:.1} mm, volume {:.1} cm³", report.volume_cm3);
            println!(
                "  {} convex piece{} (what the camera, the judge and the engine use): {:.1} % of the solid \
                 covered, {:.1} % of the pieces outside it",
                report.convex_pieces,
                if report.convex_pieces == 1 { "" } else { "s" },
                100.0 * report.coverage,
                100.0 * report.excess
            );
        }
        if let Some(path) = &self.preview {
            let camera = ugrasp_robot::Camera::shipped()?;
            let (w, h, rgb) = model.preview(&camera);
            ugrasp_data::codec::write_rgb8(path, w, h, &rgb).map_err(anyhow::Error::msg).context("--preview")?;
            if !self.json {
                println!("  preview: {}", path.display());
            }
        }
        Ok(())
    }
}
