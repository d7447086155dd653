//! The Jacquard dataset: per sample `K_ID_RGB.png`, `K_ID_stereo_depth.tiff` (the measured,
//! noisy depth), `K_ID_perfect_depth.tiff` (noise-free), `K_ID_mask.png` (object > 127) and
//! `K_ID_grasps.txt` (`x;y;θ°;opening;jaw` per line, image y down so θ is clockwise as seen:
//! the loader negates it), in one folder per object (the object-wise split's identity).

use std::path::{Path, PathBuf};

use crate::codec;
use crate::rect::{wrap_angle, GraspRect};
use crate::sample::{read_err, Dataset, DatasetError, ObjectInfo, Sample, SampleError};

/// A Jacquard dataset (any folder tree holding `*_RGB.png` files).
#[derive(Debug, Clone)]
pub struct JacquardDataset {
    root: PathBuf,
    /// Each sample's path prefix (`…/K_ID_`).
    prefixes: Vec<PathBuf>,
}

fn find(dir: &Path, depth: usize, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    for entry in std::fs::read_dir(dir)?.filter_map(|e| e.ok()) {
        let path = entry.path();
        if path.is_dir() && depth > 0 {
            find(&path, depth - 1, out)?;
        } else if let Some(prefix) = path.to_str().and_then(|s| s.strip_suffix("RGB.png")) {
            out.push(PathBuf::from(prefix));
        }
    }
    Ok(())
}

/// Reads a Jacquard grasp file into rectangles in our convention (angle anticlockwise as seen).
pub fn read_grasps(path: &Path) -> Result<Vec<GraspRect>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read: {e}"))?;
    let mut rects = Vec::new();
    for (n, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let v: Result<Vec<f64>, _> = line.split(';').map(|s| s.trim().parse::<f64>()).collect();
        let v = v.map_err(|_| format!("line {}: `{line}` is not x;y;θ;opening;jaw", n + 1))?;
        if v.len() != 5 {
            return Err(format!("line {}: {} fields, expected x;y;θ;opening;jaw", n + 1, v.len()));
        }
        let rect = GraspRect { x: v[0], y: v[1], angle: wrap_angle(-v[2].to_radians()), width: v[3], jaw: v[4] };
        if !rect.is_valid() {
            return Err(format!("line {}: `{line}` is not finite or has no size", n + 1));
        }
        rects.push(rect);
    }
    Ok(rects)
}

/// One grasp as a Jacquard line (θ clockwise as seen, degrees).
pub fn grasp_line(rect: &GraspRect) -> String {
    format!("{:.3};{:.3};{:.3};{:.3};{:.3}", rect.x, rect.y, -rect.angle.to_degrees(), rect.width, rect.jaw)
}

impl JacquardDataset {
    /// Lists every `*_RGB.png` under `root` (up to three folders deep).
    pub fn open(root: &Path) -> Result<Self, DatasetError> {
        let mut prefixes = Vec::new();
        find(root, 3, &mut prefixes).map_err(|e| read_err(root, e))?;
        prefixes.sort();
        Ok(Self { root: root.into(), prefixes })
    }

    fn file(&self, i: usize, suffix: &str) -> PathBuf {
        let mut s = self.prefixes[i].clone().into_os_string();
        s.push(suffix);
        s.into()
    }
}

impl Dataset for JacquardDataset {
    fn format(&self) -> &'static str {
        "jacquard"
    }

    fn root(&self) -> &Path {
        &self.root
    }

    fn len(&self) -> usize {
        self.prefixes.len()
    }

    fn sample_name(&self, i: usize) -> String {
        let p = self.prefixes[i].strip_prefix(&self.root).unwrap_or(&self.prefixes[i]);
        p.to_string_lossy().trim_end_matches('_').to_owned()
    }

    fn group(&self, i: usize) -> Option<String> {
        let parent = self.prefixes[i].parent()?;
        (parent != self.root).then(|| parent.file_name().map(|n| n.to_string_lossy().into_owned())).flatten()
    }

    fn load(&self, i: usize) -> Result<Sample, SampleError> {
        let name = self.sample_name(i);
        let err = |path: &Path, reason: String| SampleError::new(&name, path, reason);
        let color_path = self.file(i, "RGB.png");
        let color = codec::read_rgb8(&color_path).map_err(|r| err(&color_path, r))?;
        let (w, h) = (color.width, color.height);
        let read_depth = |path: &Path| {
            codec::read_tiff_f32(path).and_then(|d| d.sized_as(w, h, "color image")).map_err(|r| err(path, r))
        };
        let stereo = self.file(i, "stereo_depth.tiff");
        let perfect = self.file(i, "perfect_depth.tiff");
        let ideal = if perfect.is_file() { Some(read_depth(&perfect)?.data) } else { None };
        // Without the stereo depth, the perfect depth stands in as the measurement.
        let depth = if stereo.is_file() {
            read_depth(&stereo)?.data
        } else {
            ideal.clone().ok_or_else(|| err(&stereo, "missing, and no perfect depth either".into()))?
        };
        let depth = depth.into_iter().map(|d| if d.is_finite() && d > 0.0 { d } else { 0.0 }).collect();
        let mask_path = self.file(i, "mask.png");
        let mask = codec::read_gray8(&mask_path)
            .and_then(|m| m.sized_as(w, h, "color image"))
            .map_err(|r| err(&mask_path, r))?;
        let grasps_path = self.file(i, "grasps.txt");
        let rects = read_grasps(&grasps_path).map_err(|r| err(&grasps_path, r))?;
        let group = self.group(i);
        let sample = Sample {
            name: name.clone(),
            width: w,
            height: h,
            color: color.data,
            depth,
            mask: Some(mask.data.into_iter().map(|m| u8::from(m > 127)).collect()),
            camera: None,
            // Jacquard's grasps are the ones that held in its simulated trials.
            rect_held: Some(vec![true; rects.len()]),
            rects,
            ideal_depth: ideal,
            objects: vec![ObjectInfo {
                index: 1,
                name: group.clone().unwrap_or_else(|| "object".into()),
                kind: String::new(),
                family: None,
            }],
            group,
        };
        sample.check().map_err(|r| err(&color_path, r))?;
        Ok(sample)
    }
}
