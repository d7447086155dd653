//! The normal service's logic, apart from the bus: frames in, answers out.

use std::collections::VecDeque;

use ugrasp_msgs::{CameraInfo, Header, Image, NormalQuery, NormalResponse, SurfaceNormal, Time};
use ugrasp_robot::{point_msg, quaternion_msg, vector_msg};

use crate::normals::{approach_rotation, estimate_normal, DepthView, NormalParams, Pinhole};

/// A depth frame ready for queries.
#[derive(Debug, Clone)]
pub struct DepthFrame {
    /// Stamp and optical frame.
    pub header: Header,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Depth (m), NaN where missing.
    pub depth: Vec<f32>,
    /// Camera model of the frame.
    pub camera: Pinhole,
}

impl DepthFrame {
    /// A frame from a depth image and its calibration; an error says what does not fit.
    pub fn new(image: &Image, info: &CameraInfo) -> Result<Self, String> {
        let depth = image.depth_m()?;
        if (info.width, info.height) != (image.width, image.height) {
            return Err(format!(
                "camera info is for {}×{} but the depth image is {}×{}",
                info.width, info.height, image.width, image.height
            ));
        }
        let (fx, fy, cx, cy) = info.intrinsics();
        if !(fx > 0.0 && fy > 0.0) {
            return Err(format!("camera info has no focal length (fx {fx}, fy {fy})"));
        }
        Ok(Self {
            header: image.header.clone(),
            width: image.width as usize,
            height: image.height as usize,
            depth,
            camera: Pinhole { fx, fy, cx, cy },
        })
    }

    /// The normal at one pixel, as the wire message.
    pub fn surface_normal(&self, u: f64, v: f64, params: &NormalParams) -> SurfaceNormal {
        let view = DepthView { width: self.width, height: self.height, depth: &self.depth };
        match estimate_normal(&view, &self.camera, u, v, params) {
            Ok(est) => {
                let q = approach_rotation(&est.normal);
                SurfaceNormal {
                    valid: true,
                    error: String::new(),
                    normal: vector_msg(&est.normal),
                    point: point_msg(&est.point),
                    approach: quaternion_msg(&q),
                    residual_m: est.residual_m as f32,
                    points_used: est.points_used as u32,
                }
            }
            Err(e) => SurfaceNormal { valid: false, error: e.to_string(), ..Default::default() },
        }
    }
}

/// The newest depth frames, answering normal queries.
#[derive(Debug)]
pub struct NormalService {
    frames: VecDeque<DepthFrame>,
    capacity: usize,
    /// How the fit chooses its points.
    pub params: NormalParams,
}

impl NormalService {
    /// A service keeping the `capacity` newest frames.
    pub fn new(params: NormalParams, capacity: usize) -> Self {
        Self { frames: VecDeque::with_capacity(capacity.max(1)), capacity: capacity.max(1), params }
    }

    /// Adds the newest frame, forgetting the oldest beyond capacity.
    pub fn push(&mut self, frame: DepthFrame) {
        if self.frames.len() == self.capacity {
            self.frames.pop_front();
        }
        self.frames.push_back(frame);
    }

    /// The frame with this stamp, or the newest for a zero stamp.
    pub fn frame(&self, stamp: Time) -> Result<&DepthFrame, String> {
        let newest = self.frames.back().ok_or("no depth frame received yet")?;
        if stamp == Time::default() {
            return Ok(newest);
        }
        self.frames.iter().rev().find(|f| f.header.stamp == stamp).ok_or_else(|| {
            let oldest = self.frames.front().map_or(0.0, |f| f.header.stamp.as_secs_f64());
            format!(
                "no depth frame with stamp {:.6}; kept frames span {:.6} … {:.6}",
                stamp.as_secs_f64(),
                oldest,
                newest.header.stamp.as_secs_f64()
            )
        })
    }

    /// Answers a query: an error for the whole query (no frame), else one entry per pixel.
    pub fn answer(&self, query: &NormalQuery) -> Result<NormalResponse, String> {
        let frame = self.frame(query.stamp)?;
        if query.pixels.is_empty() {
            return Err("the query names no pixel".into());
        }
        let normals =
            query.pixels.iter().map(|p| frame.surface_normal(f64::from(p.u), f64::from(p.v), &self.params)).collect();
        Ok(NormalResponse { header: frame.header.clone(), normals })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenes::{render, tilted_plane, CAMERA, HEIGHT, WIDTH};
    use ugrasp_msgs::Pixel;

    fn frame(sec: i32) -> DepthFrame {
        DepthFrame {
            header: Header::new(Time { sec, nanosec: 0 }, "cam"),
            width: WIDTH,
            height: HEIGHT,
            depth: render(&[tilted_plane(0.5, 0.3, 0.0)]),
            camera: CAMERA,
        }
    }

    #[test]
    fn queries_pick_the_frame_by_stamp_and_report_per_pixel_errors() {
        let mut service = NormalService::new(NormalParams::default(), 2);
        let query = |sec, pixels: Vec<Pixel>| NormalQuery { stamp: Time { sec, nanosec: 0 }, pixels };
        let centre = vec![Pixel { u: 320.0, v: 240.0 }];
        assert_eq!(service.answer(&query(0, centre.clone())).unwrap_err(), "no depth frame received yet");
        for sec in 1..=3 {
            service.push(frame(sec));
        }
        assert_eq!(service.answer(&query(0, centre.clone())).unwrap().header.stamp.sec, 3);
        assert_eq!(service.answer(&query(2, centre.clone())).unwrap().header.stamp.sec, 2);
        let gone = service.answer(&query(1, centre)).unwrap_err();
        assert!(gone.contains("no depth frame with stamp 1.000000") && gone.contains("2.000000 … 3.000000"), "{gone}");
        assert!(service.answer(&query(0, vec![])).is_err());
        let r = service.answer(&query(0, vec![Pixel { u: 320.0, v: 240.0 }, Pixel { u: 700.0, v: 10.0 }])).unwrap();
        assert!(r.normals[0].valid && r.normals[0].points_used > 100);
        assert!(!r.normals[1].valid && r.normals[1].error.contains("outside the 640×480 image"));
    }

    #[test]
    fn frames_that_do_not_fit_their_calibration_are_refused() {
        let h = Header::default();
        let image = Image::from_depth_m(h.clone(), 4, 2, &[0.5; 8]);
        let info = CameraInfo::pinhole(h.clone(), 4, 3, 600.0, 600.0, 2.0, 1.0);
        assert!(DepthFrame::new(&image, &info).unwrap_err().contains("4×3 but the depth image is 4×2"));
        let rgb = Image::from_rgb8(h.clone(), 4, 2, vec![0; 24]);
        let info = CameraInfo::pinhole(h, 4, 2, 600.0, 600.0, 2.0, 1.0);
        assert!(DepthFrame::new(&rgb, &info).unwrap_err().contains("not a depth encoding"));
        assert!(DepthFrame::new(&image, &info).is_ok());
    }
}
