//! Opening a dataset whatever its format: the formats know the interface, this knows the formats.

use std::path::Path;

use crate::sample::{Dataset, DatasetError};
use crate::{cornell, folder, jacquard};

/// Opens the dataset in `path`, whatever its format: a folder with `dataset.json` (ours),
/// Cornell's `01…10` folders, or Jacquard's `*_RGB.png` files.
pub fn open(path: &Path) -> Result<Box<dyn Dataset>, DatasetError> {
    if !path.is_dir() {
        return Err(DatasetError::Read { path: path.into(), reason: "not a folder".into() });
    }
    if path.join(folder::INDEX_FILE).is_file() {
        return Ok(Box::new(folder::FolderDataset::open(path)?));
    }
    let cornell = cornell::CornellDataset::open(path)?;
    if !cornell.is_empty() {
        return Ok(Box::new(cornell));
    }
    let jacquard = jacquard::JacquardDataset::open(path)?;
    if !jacquard.is_empty() {
        return Ok(Box::new(jacquard));
    }
    Err(DatasetError::Unknown(path.into()))
}
