//! Reading and writing the images of a dataset through the `image` (PNG) and `tiff` crates;
//! every error is a reason a person can act on.

use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::Path;

use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder};

/// A decoded image: its size and row-major values.
#[derive(Debug, Clone, PartialEq)]
pub struct Raster<T> {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Values, row-major (interleaved channels).
    pub data: Vec<T>,
}

impl<T> Raster<T> {
    /// The raster if it is `width`×`height`; else why not, naming `other` (what it must match).
    pub fn sized_as(self, width: usize, height: usize, other: &str) -> Result<Self, String> {
        if (self.width, self.height) == (width, height) {
            Ok(self)
        } else {
            Err(format!("is {}×{}, the {other} {width}×{height}", self.width, self.height))
        }
    }
}

fn open_image(path: &Path) -> Result<image::DynamicImage, String> {
    let reader = image::ImageReader::open(path).map_err(|e| format!("cannot open: {e}"))?;
    let reader = reader.with_guessed_format().map_err(|e| format!("cannot read: {e}"))?;
    reader.decode().map_err(|e| format!("not a readable image: {e}"))
}

/// An 8-bit RGB image (gray or RGBA images are converted).
pub fn read_rgb8(path: &Path) -> Result<Raster<u8>, String> {
    let img = open_image(path)?.into_rgb8();
    Ok(Raster { width: img.width() as usize, height: img.height() as usize, data: img.into_raw() })
}

/// An 8-bit single-channel image (color images: their first channel).
pub fn read_gray8(path: &Path) -> Result<Raster<u8>, String> {
    let img = open_image(path)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let data = match img {
        image::DynamicImage::ImageLuma8(g) => g.into_raw(),
        other => other.into_rgb8().pixels().map(|p| p.0[0]).collect(),
    };
    Ok(Raster { width: w, height: h, data })
}

/// A depth image: a 16-bit PNG in units of `png_unit_m` metres, or a 32-bit float TIFF in
/// metres, chosen by the extension. Missing depth reads as 0.
pub fn read_depth(path: &Path, png_unit_m: f64) -> Result<Raster<f32>, String> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    if ext == "tif" || ext == "tiff" {
        return read_tiff_f32(path);
    }
    let img = open_image(path)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let image::DynamicImage::ImageLuma16(g) = img else {
        return Err(format!("a depth PNG must be 16-bit gray, this one is {:?}", img.color()));
    };
    let data = g.into_raw().into_iter().map(|v| (f64::from(v) * png_unit_m) as f32).collect();
    Ok(Raster { width: w, height: h, data })
}

/// A 32-bit float gray TIFF (Jacquard's depth, ours in metres); NaN and negative values are
/// returned as they are.
pub fn read_tiff_f32(path: &Path) -> Result<Raster<f32>, String> {
    let file = File::open(path).map_err(|e| format!("cannot open: {e}"))?;
    let mut decoder = tiff::decoder::Decoder::new(BufReader::new(file)).map_err(|e| format!("not a TIFF: {e}"))?;
    let (w, h) = decoder.dimensions().map_err(|e| format!("bad TIFF header: {e}"))?;
    let data = match decoder.read_image().map_err(|e| format!("bad TIFF data: {e}"))? {
        tiff::decoder::DecodingResult::F32(v) => v,
        tiff::decoder::DecodingResult::F64(v) => v.into_iter().map(|x| x as f32).collect(),
        _ => return Err("a depth TIFF must hold 32- or 64-bit floats".into()),
    };
    if data.len() != w as usize * h as usize {
        return Err(format!("a {w}×{h} TIFF holds {} values (one channel expected)", data.len()));
    }
    Ok(Raster { width: w as usize, height: h as usize, data })
}

fn png_out(path: &Path, w: usize, h: usize, bytes: &[u8], color: ExtendedColorType) -> Result<(), String> {
    let file = File::create(path).map_err(|e| format!("{}: cannot create: {e}", path.display()))?;
    // Fast compression: datasets are written by the thousand, and read far more than written.
    PngEncoder::new_with_quality(BufWriter::new(file), CompressionType::Fast, FilterType::Sub)
        .write_image(bytes, w as u32, h as u32, color)
        .map_err(|e| format!("{}: cannot write: {e}", path.display()))
}

/// Writes an 8-bit RGB PNG.
pub fn write_rgb8(path: &Path, w: usize, h: usize, rgb: &[u8]) -> Result<(), String> {
    png_out(path, w, h, rgb, ExtendedColorType::Rgb8)
}

/// Writes an 8-bit gray PNG.
pub fn write_gray8(path: &Path, w: usize, h: usize, gray: &[u8]) -> Result<(), String> {
    png_out(path, w, h, gray, ExtendedColorType::L8)
}

/// Writes depth (m) as a 16-bit PNG in units of `unit_m` (0 stays 0: missing; values beyond
/// the range saturate).
pub fn write_depth_png(path: &Path, w: usize, h: usize, depth: &[f32], unit_m: f64) -> Result<(), String> {
    let values: Vec<u16> = depth
        .iter()
        .map(|&d| if d.is_finite() && d > 0.0 { (f64::from(d) / unit_m).round().clamp(1.0, 65535.0) as u16 } else { 0 })
        .collect();
    let buffer = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(w as u32, h as u32, values)
        .ok_or_else(|| format!("{}: {} depth values for a {w}×{h} image", path.display(), depth.len()))?;
    let file = File::create(path).map_err(|e| format!("{}: cannot create: {e}", path.display()))?;
    // The buffer's encoder call takes care of PNG's big-endian samples.
    buffer
        .write_with_encoder(PngEncoder::new_with_quality(BufWriter::new(file), CompressionType::Fast, FilterType::Sub))
        .map_err(|e| format!("{}: cannot write: {e}", path.display()))
}

/// Writes depth (m) as a 32-bit float gray TIFF.
pub fn write_tiff_f32(path: &Path, w: usize, h: usize, depth: &[f32]) -> Result<(), String> {
    let file = File::create(path).map_err(|e| format!("{}: cannot create: {e}", path.display()))?;
    let mut encoder =
        tiff::encoder::TiffEncoder::new(BufWriter::new(file)).map_err(|e| format!("{}: {e}", path.display()))?;
    encoder
        .write_image::<tiff::encoder::colortype::Gray32Float>(w as u32, h as u32, depth)
        .map_err(|e| format!("{}: cannot write: {e}", path.display()))
}
