//! Grasp data for UG-Net V3: the paper's labels from object masks (`labels`), grasp rectangles
//! and the rectangle metric (`rect`), datasets read through one interface (`Dataset`: our own
//! folder format, Cornell, Jacquard), overlays for people (`overlay`), and the training loader
//! with perception's preprocessing, augmentation, the seeded split and prefetch (`training`).
//!
//! Conventions: pixel centres at integer coordinates, x right, y down; grasp angles
//! anticlockwise as seen in [−π/2, π/2), the closing line along (cos φ, −sin φ).
//!
//! Use: `ugrasp_data::open(path)` reads any dataset folder as a `Dataset` (`len`, `load(i)`);
//! `label_objects` labels a mask; `RectMetric` scores a grasp against the truth; `ugrasp synth`,
//! `label`, `train` and `eval` are built on it.

pub mod codec;
pub mod cornell;
mod detect;
pub mod folder;
pub mod jacquard;
pub mod labels;
pub mod overlay;
pub mod rect;
mod sample;
pub mod training;

pub use detect::open;
pub use folder::{DatasetIndex, FolderDataset, SampleInfo};
pub use labels::{
    finger_reach_m, grasp_maps, label_object, label_objects, label_objects_with_fields, label_objects_within_reach,
    label_objects_within_reach_with_fields, within_reach, GraspMaps, ObjectField, ObjectLabel, Window,
};
pub use rect::{angle_difference, wrap_angle, GraspRect, RectMetric};
pub use sample::{Dataset, DatasetError, Joined, LoadSummary, ObjectInfo, Sample, SampleError};
pub use training::{Augment, Batch, LabelRule, LoaderConfig, Split, SplitBy, Targets, TrainingSample};
