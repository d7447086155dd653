//! The project's own dataset folder (`docs/data.md`): per sample `NAME_color.png`,
//! `NAME_depth.png` (16-bit, `depth_png_unit_m` metres per step) or `NAME_depth.tiff` (float,
//! metres), `NAME_mask.png` (object index + 1), `NAME_info.json` (camera, objects, rectangles),
//! optionally `NAME_ideal_depth.png|tiff`; and `dataset.json` with counts, seed and settings.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use ugrasp_robot::Camera;

use crate::codec;
use crate::rect::GraspRect;
use crate::sample::{read_err, Dataset, DatasetError, ObjectInfo, Sample, SampleError};

/// The index file that marks a folder as ours.
pub const INDEX_FILE: &str = "dataset.json";

/// Metres per step of a 16-bit depth PNG unless `dataset.json` says otherwise (millimetres).
pub const DEFAULT_DEPTH_UNIT_M: f64 = 0.001;

/// What `dataset.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetIndex {
    /// Always `ugrasp`.
    pub format: String,
    /// Samples written.
    pub samples: usize,
    /// Metres per step of the 16-bit depth PNGs.
    #[serde(default = "default_unit")]
    pub depth_png_unit_m: f64,
    /// The seed it was generated from, if generated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Whatever the generator records: its settings and its checks.
    #[serde(default, skip_serializing_if = "serde_json::Value::is_null")]
    pub generator: serde_json::Value,
}

impl DatasetIndex {
    /// The index of `samples` samples with depth PNGs in steps of `depth_png_unit_m`, no generator.
    pub fn new(samples: usize, depth_png_unit_m: f64) -> Self {
        Self { format: "ugrasp".into(), samples, depth_png_unit_m, seed: None, generator: serde_json::Value::Null }
    }
}

fn default_unit() -> f64 {
    DEFAULT_DEPTH_UNIT_M
}

/// What `NAME_info.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleInfo {
    /// Intrinsics.
    pub camera: Option<Camera>,
    /// The objects of the mask.
    #[serde(default)]
    pub objects: Vec<ObjectInfo>,
    /// Ground-truth grasp rectangles (px; angle in rad, anticlockwise as seen).
    #[serde(default)]
    pub rects: Vec<GraspRect>,
    /// Whether each rectangle held when the writer tried it (the generator's grasp trials).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rect_held: Option<Vec<bool>>,
    /// The identity an object-wise split groups by.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub group: Option<String>,
    /// Anything else the writer records (the view, the generator's checks).
    #[serde(default, skip_serializing_if = "serde_json::Value::is_null")]
    pub extra: serde_json::Value,
}

/// A dataset in our folder format.
#[derive(Debug, Clone)]
pub struct FolderDataset {
    root: PathBuf,
    index: DatasetIndex,
    names: Vec<String>,
}

impl FolderDataset {
    /// Opens `root`: reads `dataset.json` and lists the samples by their color images.
    pub fn open(root: &Path) -> Result<Self, DatasetError> {
        let index_path = root.join(INDEX_FILE);
        let text = std::fs::read_to_string(&index_path).map_err(|e| read_err(&index_path, e))?;
        let index: DatasetIndex = serde_json::from_str(&text).map_err(|e| read_err(&index_path, e))?;
        if !(index.depth_png_unit_m > 0.0 && index.depth_png_unit_m.is_finite()) {
            return Err(read_err(
                &index_path,
                format!("depth_png_unit_m must be positive, got {}", index.depth_png_unit_m),
            ));
        }
        let mut names: Vec<String> = std::fs::read_dir(root)
            .map_err(|e| read_err(root, e))?
            .filter_map(|e| e.ok())
            .filter_map(|e| e.file_name().to_str()?.strip_suffix("_color.png").map(str::to_owned))
            .collect();
        names.sort();
        Ok(Self { root: root.into(), index, names })
    }

    /// The index.
    pub fn index(&self) -> &DatasetIndex {
        &self.index
    }

    /// The path of a sample's file with this suffix.
    pub fn file(&self, name: &str, suffix: &str) -> PathBuf {
        self.root.join(format!("{name}_{suffix}"))
    }

    fn depth_file(&self, name: &str, what: &str) -> Option<PathBuf> {
        ["png", "tiff", "tif"].iter().map(|ext| self.file(name, &format!("{what}.{ext}"))).find(|p| p.is_file())
    }

    /// The info of a sample, if its `NAME_info.json` exists.
    pub fn info(&self, name: &str) -> Result<Option<SampleInfo>, SampleError> {
        let path = self.file(name, "info.json");
        if !path.is_file() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path).map_err(|e| SampleError::new(name, &path, e.to_string()))?;
        serde_json::from_str(&text).map(Some).map_err(|e| SampleError::new(name, &path, e.to_string()))
    }
}

impl Dataset for FolderDataset {
    fn format(&self) -> &'static str {
        "ugrasp"
    }

    fn root(&self) -> &Path {
        &self.root
    }

    fn len(&self) -> usize {
        self.names.len()
    }

    fn sample_name(&self, i: usize) -> String {
        self.names[i].clone()
    }

    fn group(&self, i: usize) -> Option<String> {
        self.info(&self.names[i]).ok().flatten().and_then(|info| info.group)
    }

    fn load(&self, i: usize) -> Result<Sample, SampleError> {
        let name = &self.names[i];
        let err = |path: &Path, reason: String| SampleError::new(name, path, reason);
        let color_path = self.file(name, "color.png");
        let color = codec::read_rgb8(&color_path).map_err(|r| err(&color_path, r))?;
        let (w, h) = (color.width, color.height);
        let unit = self.index.depth_png_unit_m;
        let depth_path =
            self.depth_file(name, "depth").ok_or_else(|| err(&self.file(name, "depth.png"), "missing".into()))?;
        let depth = codec::read_depth(&depth_path, unit)
            .and_then(|d| d.sized_as(w, h, "color image"))
            .map_err(|r| err(&depth_path, r))?;
        let mask_path = self.file(name, "mask.png");
        let mask = if mask_path.is_file() {
            let m = codec::read_gray8(&mask_path)
                .and_then(|m| m.sized_as(w, h, "color image"))
                .map_err(|r| err(&mask_path, r))?;
            Some(m.data)
        } else {
            None
        };
        let ideal_depth = match self.depth_file(name, "ideal_depth") {
            Some(path) => {
                let d = codec::read_depth(&path, unit)
                    .and_then(|d| d.sized_as(w, h, "color image"))
                    .map_err(|r| err(&path, r))?;
                Some(d.data)
            }
            None => None,
        };
        let info = self.info(name)?;
        let info_path = self.file(name, "info.json");
        let sample = Sample {
            name: name.clone(),
            width: w,
            height: h,
            color: color.data,
            depth: depth.data,
            mask,
            camera: info.as_ref().and_then(|i| i.camera),
            rects: info.as_ref().map(|i| i.rects.clone()).unwrap_or_default(),
            rect_held: info.as_ref().and_then(|i| i.rect_held.clone()),
            ideal_depth,
            objects: info.as_ref().map(|i| i.objects.clone()).unwrap_or_default(),
            group: info.and_then(|i| i.group),
        };
        sample.check().map_err(|r| err(&info_path, r))?;
        Ok(sample)
    }
}

/// Writes one sample into `root` in our format (depth as 16-bit PNGs of `depth_unit_m`), with
/// `extra` in its info file.
pub fn write_sample(root: &Path, sample: &Sample, depth_unit_m: f64, extra: serde_json::Value) -> Result<(), String> {
    sample.check().map_err(|r| format!("sample {}: {r}", sample.name))?;
    let file = |suffix: &str| root.join(format!("{}_{suffix}", sample.name));
    let (w, h) = (sample.width, sample.height);
    codec::write_rgb8(&file("color.png"), w, h, &sample.color)?;
    codec::write_depth_png(&file("depth.png"), w, h, &sample.depth, depth_unit_m)?;
    if let Some(mask) = &sample.mask {
        codec::write_gray8(&file("mask.png"), w, h, mask)?;
    }
    if let Some(ideal) = &sample.ideal_depth {
        codec::write_depth_png(&file("ideal_depth.png"), w, h, ideal, depth_unit_m)?;
    }
    let info = SampleInfo {
        camera: sample.camera,
        objects: sample.objects.clone(),
        rects: sample.rects.clone(),
        rect_held: sample.rect_held.clone(),
        group: sample.group.clone(),
        extra,
    };
    let path = file("info.json");
    let text = serde_json::to_string_pretty(&info).map_err(|e| format!("{}: {e}", path.display()))?;
    std::fs::write(&path, text).map_err(|e| format!("{}: cannot write: {e}", path.display()))
}

/// Writes `dataset.json` into `root`.
pub fn write_index(root: &Path, index: &DatasetIndex) -> Result<(), String> {
    let path = root.join(INDEX_FILE);
    let text = serde_json::to_string_pretty(index).map_err(|e| format!("{}: {e}", path.display()))?;
    std::fs::write(&path, text).map_err(|e| format!("{}: cannot write: {e}", path.display()))
}
