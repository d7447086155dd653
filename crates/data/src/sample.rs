//! A dataset sample, the one interface every format is read through, and the errors that name
//! the file and the reason.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use ugrasp_robot::Camera;

use crate::rect::GraspRect;

/// An object of a sample: its mask value and identity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectInfo {
    /// Its value in the object mask (index + 1).
    pub index: u8,
    /// Its name in the scene, e.g. `bottle_2`.
    pub name: String,
    /// What kind of object, e.g. `bottle`.
    #[serde(default)]
    pub kind: String,
    /// The family it was drawn from (`adversarial`, `household`, `bottles`), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub family: Option<String>,
}

/// One RGB-D sample, whatever the format it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Its name in the dataset (unique), e.g. `000042` or `03/pcd0302`.
    pub name: String,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// rgb8, row-major.
    pub color: Vec<u8>,
    /// Measured depth (m), 0 where missing.
    pub depth: Vec<f32>,
    /// Object-index mask: 0 the background, else the object's index + 1.
    pub mask: Option<Vec<u8>>,
    /// Intrinsics, where known.
    pub camera: Option<Camera>,
    /// Ground-truth grasp rectangles (px), if the dataset has them.
    pub rects: Vec<GraspRect>,
    /// Whether each of `rects` held when it was tried (a simulated grasp trial), where the
    /// dataset records it: every one of Jacquard's, ours per rectangle.
    pub rect_held: Option<Vec<bool>>,
    /// Noise-free depth (m), 0 where nothing, if the dataset has it.
    pub ideal_depth: Option<Vec<f32>>,
    /// The objects the mask holds, where known.
    pub objects: Vec<ObjectInfo>,
    /// The identity the object-wise split groups by (an object or a scene), where known.
    pub group: Option<String>,
}

impl Sample {
    /// The rectangles that held when tried; `None` where the dataset records no trials.
    pub fn held_rects(&self) -> Option<impl Iterator<Item = &GraspRect> + Clone> {
        let held = self.rect_held.as_ref()?;
        Some(self.rects.iter().zip(held).filter(|(_, &ok)| ok).map(|(r, _)| r))
    }

    /// 1 where the measured depth is valid.
    pub fn valid(&self) -> Vec<bool> {
        self.depth.iter().map(|&d| !ugrasp_model::is_missing(d)).collect()
    }

    /// Checks that every buffer matches the sample's size and that rectangles are finite; the
    /// reason names the buffer.
    pub fn check(&self) -> Result<(), String> {
        let n = self.width * self.height;
        if n == 0 {
            return Err("the image is empty".into());
        }
        let sized = |what: &str, got: usize, per: usize| {
            if got == n * per {
                Ok(())
            } else {
                Err(format!("{what} holds {got} values, a {}×{} image needs {}", self.width, self.height, n * per))
            }
        };
        sized("color", self.color.len(), 3)?;
        sized("depth", self.depth.len(), 1)?;
        if let Some(mask) = &self.mask {
            sized("mask", mask.len(), 1)?;
        }
        if let Some(ideal) = &self.ideal_depth {
            sized("noise-free depth", ideal.len(), 1)?;
        }
        if let Some(bad) = self.rects.iter().position(|r| !r.is_valid()) {
            return Err(format!("grasp rectangle {bad} is not finite or has no size: {:?}", self.rects[bad]));
        }
        if let Some(held) = self.rect_held.as_ref().filter(|h| h.len() != self.rects.len()) {
            return Err(format!("rect_held has {} verdicts for {} grasp rectangles", held.len(), self.rects.len()));
        }
        Ok(())
    }
}

/// Why a sample cannot be read: the file and the reason.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}: {reason}", file.display())]
pub struct SampleError {
    /// The sample's name.
    pub sample: String,
    /// The file at fault.
    pub file: PathBuf,
    /// What is wrong with it.
    pub reason: String,
}

impl SampleError {
    /// An error of `sample` about `file`.
    pub fn new(sample: &str, file: &Path, reason: impl Into<String>) -> Self {
        Self { sample: sample.into(), file: file.into(), reason: reason.into() }
    }
}

/// Why a dataset cannot be opened at all.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetError {
    /// A file or folder cannot be read.
    #[error("{}: {reason}", path.display())]
    Read {
        /// The path.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The folder holds no dataset of a known format.
    #[error("{}: not a dataset: no dataset.json (ugrasp folder), no 01…10 folders of pcdNNNNr.png (Cornell), no *_RGB.png (Jacquard)", .0.display())]
    Unknown(PathBuf),
}

/// A dataset: named samples, read one at a time. Loading never panics; a bad sample is an
/// error naming its file.
pub trait Dataset: Send + Sync {
    /// The format's name (`ugrasp`, `cornell`, `jacquard`).
    fn format(&self) -> &'static str;
    /// The folder it was opened from.
    fn root(&self) -> &Path;
    /// Number of samples.
    fn len(&self) -> usize;
    /// Whether it has no sample.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The name of sample `i`.
    fn sample_name(&self, i: usize) -> String;
    /// The identity sample `i` belongs to for an object-wise split, if the format knows it
    /// without reading the sample.
    fn group(&self, i: usize) -> Option<String>;
    /// Reads sample `i`.
    fn load(&self, i: usize) -> Result<Sample, SampleError>;
}

/// Several datasets read as one, in order: sample `i` of the second follows the first's last.
/// The first names the whole (its format and folder); a later one's samples are named by their
/// folder too, so that names stay unique.
pub struct Joined {
    parts: Vec<Arc<dyn Dataset>>,
}

impl Joined {
    /// The datasets `parts`, the first first.
    pub fn new(parts: Vec<Arc<dyn Dataset>>) -> Self {
        Self { parts }
    }

    /// The dataset holding sample `i`, its index there, and whether it is the first.
    fn locate(&self, mut i: usize) -> (&dyn Dataset, usize, bool) {
        for (k, part) in self.parts.iter().enumerate() {
            if i < part.len() {
                return (part.as_ref(), i, k == 0);
            }
            i -= part.len();
        }
        panic!("sample index {i} beyond the joined datasets' end")
    }
}

impl Dataset for Joined {
    fn format(&self) -> &'static str {
        self.parts.first().map_or("joined", |p| p.format())
    }
    fn root(&self) -> &Path {
        self.parts.first().map_or(Path::new(""), |p| p.root())
    }
    fn len(&self) -> usize {
        self.parts.iter().map(|p| p.len()).sum()
    }
    fn sample_name(&self, i: usize) -> String {
        let (part, j, first) = self.locate(i);
        if first {
            part.sample_name(j)
        } else {
            format!("{}/{}", part.root().display(), part.sample_name(j))
        }
    }
    fn group(&self, i: usize) -> Option<String> {
        let (part, j, first) = self.locate(i);
        let group = part.group(j)?;
        Some(if first { group } else { format!("{}/{group}", part.root().display()) })
    }
    fn load(&self, i: usize) -> Result<Sample, SampleError> {
        let (part, j, _) = self.locate(i);
        part.load(j)
    }
}

/// What a pass over a dataset met: samples read and samples skipped with their reasons.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LoadSummary {
    /// Samples read.
    pub read: usize,
    /// Samples skipped, each with its file and reason.
    pub skipped: Vec<String>,
}

impl std::fmt::Display for LoadSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} samples read, {} skipped", self.read, self.skipped.len())
    }
}

pub(crate) fn read_err(path: &Path, e: impl std::fmt::Display) -> DatasetError {
    DatasetError::Read { path: path.into(), reason: e.to_string() }
}
