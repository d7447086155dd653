//! The Cornell grasp dataset: folders `01…10` of `pcdNNNNr.png` (color), `pcdNNNN.txt` (ASCII
//! PCD point cloud, mm), `pcdNNNNcpos.txt` (positive rectangles, four `x y` lines each; a
//! rectangle with a NaN line is left out), backgrounds `pcdb_NNNN.png` (or `pcdbNNNNr.png`,
//! in `backgrounds/` or beside the images) mapped by `backgroundMapping.txt`, and optionally
//! `z.txt` (`NNNN OBJECT …` per line) for the object-wise split.
//!
//! Depth is the point's Euclidean norm / 1000 (as GG-CNN derives it), 0 where the cloud has no
//! point. The object mask is what differs from the background image (the paper extracts it this
//! way): pixels whose largest channel difference exceeds `MASK_THRESHOLD`, opened by a 3×3
//! square, the largest connected piece kept.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::codec;
use crate::rect::GraspRect;
use crate::sample::{read_err, Dataset, DatasetError, Sample, SampleError};

/// A channel difference from the background above this marks an object pixel.
pub const MASK_THRESHOLD: u8 = 30;

#[derive(Debug, Clone)]
struct Entry {
    folder: PathBuf,
    number: String,
}

/// A Cornell dataset.
#[derive(Debug, Clone)]
pub struct CornellDataset {
    root: PathBuf,
    entries: Vec<Entry>,
    backgrounds: HashMap<String, String>,
    objects: HashMap<String, String>,
}

fn four_digits(token: &str) -> Option<String> {
    let digits: String = token.chars().filter(char::is_ascii_digit).collect();
    (digits.len() >= 4).then(|| digits[digits.len() - 4..].to_owned())
}

impl CornellDataset {
    /// Lists `root`'s samples: every `pcdNNNNr.png` in its two-digit folders (none: an empty
    /// dataset, not an error).
    pub fn open(root: &Path) -> Result<Self, DatasetError> {
        let mut entries = Vec::new();
        for dir in std::fs::read_dir(root).map_err(|e| read_err(root, e))?.filter_map(|e| e.ok()) {
            let name = dir.file_name().to_string_lossy().into_owned();
            if !(name.len() == 2 && name.chars().all(|c| c.is_ascii_digit()) && dir.path().is_dir()) {
                continue;
            }
            for f in std::fs::read_dir(dir.path()).map_err(|e| read_err(&dir.path(), e))?.filter_map(|e| e.ok()) {
                let file = f.file_name().to_string_lossy().into_owned();
                if let Some(number) = file.strip_prefix("pcd").and_then(|s| s.strip_suffix("r.png")) {
                    if number.len() == 4 && number.chars().all(|c| c.is_ascii_digit()) {
                        entries.push(Entry { folder: dir.path(), number: number.to_owned() });
                    }
                }
            }
        }
        entries.sort_by(|a, b| a.number.cmp(&b.number));
        let pairs = |file: &Path| -> HashMap<String, String> {
            std::fs::read_to_string(file)
                .map(|text| {
                    text.lines()
                        .filter_map(|l| {
                            let mut t = l.split_whitespace();
                            Some((four_digits(t.next()?)?, t.next()?.to_owned()))
                        })
                        .collect()
                })
                .unwrap_or_default()
        };
        let backgrounds = pairs(&root.join("backgroundMapping.txt"))
            .into_iter()
            .filter_map(|(k, v)| Some((k, four_digits(&v)?)))
            .collect();
        let objects = pairs(&root.join("z.txt"));
        Ok(Self { root: root.into(), entries, backgrounds, objects })
    }

    fn background_file(&self, entry: &Entry) -> Option<PathBuf> {
        let b = self.backgrounds.get(&entry.number)?;
        let names = [format!("pcdb_{b}.png"), format!("pcdb{b}r.png"), format!("pcdb{b}.png")];
        let dirs = [self.root.join("backgrounds"), self.root.clone(), entry.folder.clone()];
        dirs.iter().flat_map(|d| names.iter().map(move |n| d.join(n))).find(|p| p.is_file())
    }
}

/// Reads a Cornell rectangle file: four `x y` lines a rectangle; one with a NaN line is left out.
pub fn read_rects(path: &Path) -> Result<Vec<GraspRect>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read: {e}"))?;
    let mut points = Vec::new();
    for (n, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let v: Vec<&str> = line.split_whitespace().collect();
        let parse = |s: &str| s.parse::<f64>().map_err(|_| format!("line {}: `{s}` is not a number", n + 1));
        if v.len() != 2 {
            return Err(format!("line {}: expected `x y`, got `{line}`", n + 1));
        }
        points.push([parse(v[0])?, parse(v[1])?]);
    }
    if points.len() % 4 != 0 {
        return Err(format!("{} points: not a whole number of 4-corner rectangles", points.len()));
    }
    Ok(points.chunks(4).filter_map(|c| GraspRect::from_corners(&[c[0], c[1], c[2], c[3]])).collect())
}

/// Depth (m) from an ASCII PCD file whose points carry their pixel `index` (row-major, `width`
/// columns): the point's norm / 1000; 0 where no point is.
pub fn read_pcd_depth(path: &Path, width: usize, height: usize) -> Result<Vec<f32>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read: {e}"))?;
    let mut lines = text.lines().enumerate();
    let mut fields: Vec<String> = Vec::new();
    for (_, line) in lines.by_ref() {
        let mut t = line.split_whitespace();
        match t.next() {
            Some("FIELDS") => fields = t.map(str::to_owned).collect(),
            Some("DATA") => {
                if t.next() != Some("ascii") {
                    return Err("only ASCII PCD is supported (DATA ascii)".into());
                }
                break;
            }
            _ => {}
        }
    }
    let col = |name: &str| fields.iter().position(|f| f == name).ok_or_else(|| format!("no `{name}` field"));
    let (ix, iy, iz, ii) = (col("x")?, col("y")?, col("z")?, col("index")?);
    let mut depth = vec![0.0f32; width * height];
    for (n, line) in lines {
        let v: Vec<&str> = line.split_whitespace().collect();
        if v.is_empty() {
            continue;
        }
        let get = |i: usize| {
            v.get(i).and_then(|s| s.parse::<f64>().ok()).ok_or_else(|| format!("line {}: bad point `{line}`", n + 1))
        };
        let (x, y, z, index) = (get(ix)?, get(iy)?, get(iz)?, get(ii)?);
        let index = index as usize;
        if index >= depth.len() {
            return Err(format!("line {}: pixel index {index} outside the {width}×{height} image", n + 1));
        }
        let d = (x * x + y * y + z * z).sqrt() / 1000.0;
        if d.is_finite() {
            depth[index] = d as f32;
        }
    }
    Ok(depth)
}

/// The object mask of `color` against its `background` (same size, rgb8): 1 on the object.
pub fn mask_from_background(color: &[u8], background: &[u8], width: usize, height: usize) -> Vec<u8> {
    let n = width * height;
    let raw: Vec<bool> = (0..n)
        .map(|i| (0..3).map(|c| color[i * 3 + c].abs_diff(background[i * 3 + c])).max().unwrap_or(0) > MASK_THRESHOLD)
        .collect();
    // A 3×3 opening removes speckle (erode, then dilate).
    let filter = |src: &[bool], all: bool| -> Vec<bool> {
        (0..n)
            .map(|i| {
                let (x, y) = ((i % width) as i64, (i / width) as i64);
                let mut cells = (-1..=1).flat_map(|dy| (-1..=1).map(move |dx| (x + dx, y + dy))).map(|(u, v)| {
                    u >= 0
                        && v >= 0
                        && (u as usize) < width
                        && (v as usize) < height
                        && src[v as usize * width + u as usize]
                });
                if all {
                    cells.all(|b| b)
                } else {
                    cells.any(|b| b)
                }
            })
            .collect()
    };
    let opened = filter(&filter(&raw, true), false);
    // The largest 4-connected piece.
    let mut label = vec![0u32; n];
    let (mut best, mut best_size, mut next) = (0u32, 0usize, 0u32);
    for start in 0..n {
        if !opened[start] || label[start] != 0 {
            continue;
        }
        next += 1;
        let mut stack = vec![start];
        label[start] = next;
        let mut size = 0;
        while let Some(i) = stack.pop() {
            size += 1;
            let (x, y) = (i % width, i / width);
            let around = [
                (x > 0).then(|| i - 1),
                (x + 1 < width).then(|| i + 1),
                (y > 0).then(|| i - width),
                (y + 1 < height).then(|| i + width),
            ];
            for j in around.into_iter().flatten() {
                if opened[j] && label[j] == 0 {
                    label[j] = next;
                    stack.push(j);
                }
            }
        }
        if size > best_size {
            (best, best_size) = (next, size);
        }
    }
    label.iter().map(|&l| u8::from(l != 0 && l == best)).collect()
}

impl Dataset for CornellDataset {
    fn format(&self) -> &'static str {
        "cornell"
    }

    fn root(&self) -> &Path {
        &self.root
    }

    fn len(&self) -> usize {
        self.entries.len()
    }

    fn sample_name(&self, i: usize) -> String {
        let e = &self.entries[i];
        format!("{}/pcd{}", e.folder.file_name().unwrap_or_default().to_string_lossy(), e.number)
    }

    fn group(&self, i: usize) -> Option<String> {
        self.objects.get(&self.entries[i].number).cloned()
    }

    fn load(&self, i: usize) -> Result<Sample, SampleError> {
        let e = &self.entries[i];
        let name = self.sample_name(i);
        let err = |path: &Path, reason: String| SampleError::new(&name, path, reason);
        let file = |suffix: &str| e.folder.join(format!("pcd{}{suffix}", e.number));
        let color_path = file("r.png");
        let color = codec::read_rgb8(&color_path).map_err(|r| err(&color_path, r))?;
        let (w, h) = (color.width, color.height);
        let pcd = file(".txt");
        let depth = read_pcd_depth(&pcd, w, h).map_err(|r| err(&pcd, r))?;
        let cpos = file("cpos.txt");
        let rects = read_rects(&cpos).map_err(|r| err(&cpos, r))?;
        let mask = match self.background_file(e) {
            Some(bg_path) => {
                let bg =
                    codec::read_rgb8(&bg_path).and_then(|b| b.sized_as(w, h, "image")).map_err(|r| err(&bg_path, r))?;
                Some(mask_from_background(&color.data, &bg.data, w, h))
            }
            None => None,
        };
        let sample = Sample {
            name: name.clone(),
            width: w,
            height: h,
            color: color.data,
            depth,
            mask,
            camera: None,
            rects,
            rect_held: None,
            ideal_depth: None,
            objects: Vec::new(),
            group: self.group(i),
        };
        sample.check().map_err(|r| err(&color_path, r))?;
        Ok(sample)
    }
}
