//! The oracle: the paper's labelling rule applied to the simulated world's true object mask, in
//! place of the network. It is the ceiling of the loop itself: what the planner, the arm and the
//! judge make of perfect labels, so that a network's shortfall and the loop's can be told apart.
//! With `reach`, the labels on what the fingers reach below each object's top
//! (`ugrasp_data::label_objects_within_reach` on the sensor's depth).

use ugrasp_data::{finger_reach_m, label_objects, label_objects_within_reach};
use ugrasp_msgs::{encodings, CameraInfo, GraspCandidate, Image};

/// Objects smaller than this many pixels get no label (as the training data's labels).
const MIN_AREA_PX: usize = 50;

/// One candidate per object of `mask` (mono8: 0 the table, else object index + 1), largest
/// object first: its label's centre, angle and width, quality 1, the depth the sensor saw at
/// the centre (the nearest valid pixel within 5 px; objects without one are left out); with
/// `reach`, the labels on what the fingers reach.
pub fn oracle_candidates(
    mask: &Image,
    depth: &Image,
    info: &CameraInfo,
    reach: bool,
) -> Result<Vec<GraspCandidate>, String> {
    if mask.encoding != encodings::MONO8 {
        return Err(format!("object mask is {}, not mono8", mask.encoding));
    }
    mask.validate()?;
    let (w, h) = (mask.width as usize, mask.height as usize);
    if (depth.width, depth.height) != (mask.width, mask.height) {
        return Err(format!("object mask is {w}×{h} but depth is {}×{}", depth.width, depth.height));
    }
    let values: Vec<u8> = mask.data.chunks_exact(mask.step as usize).flat_map(|row| row[..w].iter().copied()).collect();
    let depth_m = depth.depth_m()?;
    let (fx, ..) = info.intrinsics();
    let mut labels = if reach {
        // The sensor's holes filled as perception fills them: a specular hole in a ball's top
        // would otherwise cut the chord through it short.
        let filled = ugrasp_model::inpaint(&depth_m, w, h).ok_or("no valid depth in the frame")?;
        label_objects_within_reach(&values, &filled, w, h, finger_reach_m(), MIN_AREA_PX)
    } else {
        label_objects(&values, w, h, MIN_AREA_PX)
    };
    labels.sort_by_key(|l| std::cmp::Reverse(l.area_px));
    Ok(labels
        .iter()
        .filter_map(|l| {
            let (u, v) = (l.centre[0], l.centre[1]);
            let z = nearest_depth(&depth_m, w, h, u, v, 5)?;
            Some(GraspCandidate {
                u: u as f32,
                v: v as f32,
                angle: l.angle as f32,
                width_px: l.width_px as f32,
                width_m: (l.width_px * f64::from(z) / fx) as f32,
                quality: 1.0,
                depth_m: z,
                depth_estimated: false,
            })
        })
        .collect())
}

/// The valid depth nearest to pixel (u, v) within `reach` px.
fn nearest_depth(depth: &[f32], w: usize, h: usize, u: f64, v: f64, reach: i64) -> Option<f32> {
    let (cu, cv) = (u.round() as i64, v.round() as i64);
    let mut best: Option<(i64, f32)> = None;
    for dv in -reach..=reach {
        for du in -reach..=reach {
            let (x, y) = (cu + du, cv + dv);
            if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
                continue;
            }
            let d = depth[y as usize * w + x as usize];
            let r = du * du + dv * dv;
            if !ugrasp_model::is_missing(d) && best.is_none_or(|(br, _)| r < br) {
                best = Some((r, d));
            }
        }
    }
    best.map(|(_, d)| d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ugrasp_msgs::Header;

    #[test]
    fn a_hand_made_scene_gets_each_objects_label_widest_first() {
        let (w, h) = (80u32, 60u32);
        let mut mask = vec![0u8; (w * h) as usize];
        // A 30 × 10 px bar (object 1) and a 12 × 12 px square (object 2).
        for y in 10..20 {
            for x in 10..40 {
                mask[y * w as usize + x] = 1;
            }
        }
        for y in 35..47 {
            for x in 50..62 {
                mask[y * w as usize + x] = 2;
            }
        }
        let header = Header::default();
        let mut depth = vec![0.6f32; (w * h) as usize];
        // No depth at the bar's centre: the nearest valid pixel is taken.
        depth[15 * w as usize + 24] = 0.0;
        depth[14 * w as usize + 24] = 0.0;
        let info = CameraInfo::pinhole(header.clone(), w, h, 600.0, 600.0, 40.0, 30.0);
        let c = oracle_candidates(
            &Image::from_mono8(header.clone(), w, h, mask.clone()),
            &Image::from_depth_m(header.clone(), w, h, &depth),
            &info,
            false,
        )
        .unwrap();
        assert_eq!(c.len(), 2);
        // The bar is larger: first. Its shortest line through the centre is across it (10 px,
        // vertical: ±90°).
        assert!((c[0].u - 24.5).abs() < 1.0 && (c[0].v - 14.5).abs() < 1.0, "{:?}", c[0]);
        assert!((c[0].width_px - 10.0).abs() < 1.5, "{:?}", c[0]);
        assert!((c[0].angle.abs() - std::f32::consts::FRAC_PI_2).abs() < 0.05, "{:?}", c[0]);
        assert!((c[0].depth_m - 0.6).abs() < 1e-6 && (c[0].width_m - c[0].width_px * 0.6 / 600.0).abs() < 1e-6);
        assert!((c[1].u - 55.5).abs() < 1.0 && (c[1].v - 40.5).abs() < 1.0, "{:?}", c[1]);
        // A mask of another size is refused with both sizes.
        let small = Image::from_mono8(header.clone(), 40, 30, vec![0; 1200]);
        let err = oracle_candidates(&small, &Image::from_depth_m(header, w, h, &depth), &info, false).unwrap_err();
        assert!(err.contains("40×30") && err.contains("80×60"), "{err}");
    }

    #[test]
    fn the_reach_oracle_grasps_what_sticks_up_within_the_fingers_reach() {
        let (w, h) = (80u32, 60u32);
        // A 30 × 30 px block 0.60 m away with a 6 × 6 px post on its right 8 cm nearer (a neck).
        let mut mask = vec![0u8; (w * h) as usize];
        let mut depth = vec![0.9f32; (w * h) as usize];
        for y in 10..40 {
            for x in 10..40 {
                let post = (30..36).contains(&x) && (22..28).contains(&y);
                mask[y * w as usize + x] = 1;
                depth[y * w as usize + x] = if post { 0.52 } else { 0.60 };
            }
        }
        let header = Header::default();
        let info = CameraInfo::pinhole(header.clone(), w, h, 600.0, 600.0, 40.0, 30.0);
        let (mask, depth) =
            (Image::from_mono8(header.clone(), w, h, mask), Image::from_depth_m(header.clone(), w, h, &depth));
        let paper = oracle_candidates(&mask, &depth, &info, false).unwrap();
        let reach = oracle_candidates(&mask, &depth, &info, true).unwrap();
        assert!((paper[0].u - 24.5).abs() < 1.0 && (paper[0].width_px - 30.0).abs() < 1.5, "{:?}", paper[0]);
        // On the post, across its 6 px, at the post's depth.
        assert!((reach[0].u - 32.5).abs() < 1.0 && (reach[0].v - 24.5).abs() < 1.0, "{:?}", reach[0]);
        assert!((reach[0].width_px - 6.0).abs() < 1.5 && (reach[0].depth_m - 0.52).abs() < 1e-6, "{:?}", reach[0]);
    }
}
