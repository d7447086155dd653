//! `sensor_msgs`: Image, CameraInfo, RegionOfInterest, JointState.

use serde::{Deserialize, Serialize};

use crate::definition::message;
use crate::std_msgs::{Header, HEADER};

/// An uncompressed image. `data` is `height` rows of `step` bytes.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Image {
    /// Acquisition time and optical frame.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding: `rgb8`, `bgr8`, `mono8`, `16UC1` (mm), `32FC1` (m).
    pub encoding: String,
    /// 1 if multi-byte pixels are big-endian.
    pub is_bigendian: u8,
    /// Bytes per row.
    pub step: u32,
    /// Pixel bytes, row-major.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// Pixel encodings this system reads and writes.
pub mod encodings {
    /// 8-bit red, green, blue.
    pub const RGB8: &str = "rgb8";
    /// 8-bit blue, green, red.
    pub const BGR8: &str = "bgr8";
    /// 8-bit grey.
    pub const MONO8: &str = "mono8";
    /// 16-bit unsigned depth in millimetres (0 = missing).
    pub const DEPTH_16UC1: &str = "16UC1";
    /// 32-bit float depth in metres (0 or NaN = missing).
    pub const DEPTH_32FC1: &str = "32FC1";

    /// Bytes per pixel of a known encoding.
    pub fn bytes_per_pixel(encoding: &str) -> Option<u32> {
        match encoding {
            RGB8 | BGR8 => Some(3),
            MONO8 => Some(1),
            DEPTH_16UC1 => Some(2),
            DEPTH_32FC1 => Some(4),
            _ => None,
        }
    }
}

impl Image {
    /// A 32FC1 depth image (m) from row-major values.
    pub fn from_depth_m(header: Header, width: u32, height: u32, depth: &[f32]) -> Self {
        let mut data = Vec::with_capacity(depth.len() * 4);
        for d in depth {
            data.extend_from_slice(&d.to_le_bytes());
        }
        Self { header, height, width, encoding: encodings::DEPTH_32FC1.into(), is_bigendian: 0, step: width * 4, data }
    }

    /// An rgb8 image from row-major RGB bytes.
    pub fn from_rgb8(header: Header, width: u32, height: u32, data: Vec<u8>) -> Self {
        Self { header, height, width, encoding: encodings::RGB8.into(), is_bigendian: 0, step: width * 3, data }
    }

    /// A mono8 image from one byte per pixel, row-major.
    pub fn from_mono8(header: Header, width: u32, height: u32, data: Vec<u8>) -> Self {
        Self { header, height, width, encoding: encodings::MONO8.into(), is_bigendian: 0, step: width, data }
    }

    /// Depth in metres, row-major, NaN where missing, from a 32FC1 (m) or 16UC1 (mm) image.
    pub fn depth_m(&self) -> Result<Vec<f32>, String> {
        self.validate()?;
        // Validated: width × bytes per pixel fits in the step.
        let row_bytes = self.width as usize * encodings::bytes_per_pixel(&self.encoding).unwrap_or(1) as usize;
        let rows = self.data.chunks_exact(self.step as usize).map(|row| &row[..row_bytes]);
        let missing_to_nan = |d: f32| if d.is_finite() && d > 0.0 { d } else { f32::NAN };
        match self.encoding.as_str() {
            encodings::DEPTH_32FC1 => Ok(rows
                .flat_map(|row| {
                    row.chunks_exact(4).map(|b| missing_to_nan(f32::from_le_bytes([b[0], b[1], b[2], b[3]])))
                })
                .collect()),
            encodings::DEPTH_16UC1 => Ok(rows
                .flat_map(|row| {
                    row.chunks_exact(2).map(|b| missing_to_nan(f32::from(u16::from_le_bytes([b[0], b[1]])) * 1e-3))
                })
                .collect()),
            other => Err(format!("encoding '{other}' is not a depth encoding (32FC1 or 16UC1)")),
        }
    }

    /// Checks that the encoding is known and the sizes agree with the data.
    pub fn validate(&self) -> Result<(), String> {
        let bpp = encodings::bytes_per_pixel(&self.encoding)
            .ok_or_else(|| format!("unknown encoding '{}'", self.encoding))?;
        // No reader can use an image without pixels (and its rows would be 0 bytes long).
        if self.width == 0 || self.height == 0 {
            return Err(format!("the image has no pixels ({}×{})", self.width, self.height));
        }
        // In 64 bits: a hostile width or height must not overflow the check itself.
        if u64::from(self.step) < u64::from(self.width) * u64::from(bpp) {
            return Err(format!("step {} is shorter than width {} × {} bytes", self.step, self.width, bpp));
        }
        let needed = u64::from(self.step) * u64::from(self.height);
        if self.data.len() as u64 != needed {
            return Err(format!(
                "data holds {} bytes, {}×{} at step {} needs {}",
                self.data.len(),
                self.width,
                self.height,
                self.step,
                needed
            ));
        }
        if self.is_bigendian != 0 && bpp > 1 {
            return Err("big-endian pixels are not supported".into());
        }
        Ok(())
    }
}

/// A rectangle of interest within an image.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RegionOfInterest {
    /// Left column.
    pub x_offset: u32,
    /// Top row.
    pub y_offset: u32,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// True if the region is to be rectified.
    pub do_rectify: bool,
}

/// Calibration of a pinhole camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo {
    /// Time and optical frame.
    pub header: Header,
    /// Image rows.
    pub height: u32,
    /// Image columns.
    pub width: u32,
    /// Distortion model, e.g. `plumb_bob`.
    pub distortion_model: String,
    /// Distortion coefficients.
    pub d: Vec<f64>,
    /// Intrinsic matrix, row-major: fx 0 cx; 0 fy cy; 0 0 1.
    pub k: [f64; 9],
    /// Rectification rotation, row-major.
    pub r: [f64; 9],
    /// Projection matrix 3×4, row-major.
    pub p: [f64; 12],
    /// Horizontal binning.
    pub binning_x: u32,
    /// Vertical binning.
    pub binning_y: u32,
    /// Region of interest.
    pub roi: RegionOfInterest,
}

impl Default for CameraInfo {
    fn default() -> Self {
        Self::pinhole(Header::default(), 0, 0, 0.0, 0.0, 0.0, 0.0)
    }
}

impl CameraInfo {
    /// An undistorted pinhole camera with focal lengths and principal point in pixels.
    pub fn pinhole(header: Header, width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self {
            header,
            height,
            width,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            binning_x: 0,
            binning_y: 0,
            roi: RegionOfInterest::default(),
        }
    }

    /// Focal lengths and principal point (fx, fy, cx, cy) in pixels.
    pub fn intrinsics(&self) -> (f64, f64, f64, f64) {
        (self.k[0], self.k[4], self.k[2], self.k[5])
    }

    /// The point at pixel (u, v) and depth z (m) in the optical frame (x right, y down, z forward).
    pub fn back_project(&self, u: f64, v: f64, z: f64) -> [f64; 3] {
        let (fx, fy, cx, cy) = self.intrinsics();
        [(u - cx) * z / fx, (v - cy) * z / fy, z]
    }
}

/// Positions, velocities and efforts of named joints.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    /// Time of the measurement.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Positions (rad or m).
    pub position: Vec<f64>,
    /// Velocities (rad/s or m/s).
    pub velocity: Vec<f64>,
    /// Efforts (N·m or N).
    pub effort: Vec<f64>,
}

message!(
    Image,
    IMAGE,
    "sensor_msgs/msg/Image",
    [HEADER],
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n"
);
message!(
    RegionOfInterest,
    REGION_OF_INTEREST,
    "sensor_msgs/msg/RegionOfInterest",
    [],
    "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"
);
message!(
    CameraInfo,
    CAMERA_INFO,
    "sensor_msgs/msg/CameraInfo",
    [HEADER, REGION_OF_INTEREST],
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n"
);
message!(
    JointState,
    JOINT_STATE,
    "sensor_msgs/msg/JointState",
    [HEADER],
    "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n"
);
