#![doc = include_str!("../README.md")]

mod device;
mod layers;
mod nhwc;
mod ops;
mod postprocess;
mod preprocess;
mod tape;
mod ugnet;
mod views;
mod weights;

pub use device::{device_name, open_device, DeviceChoice, DeviceError};
pub use layers::{max_pool2, upsample2, Conv, DoubleConv, LayerCost, Up};
pub use nhwc::{force_kernel, FastConv, FastUp, Kernel, LayerGrads, Nhwc};
pub use ops::{CandleOps, FastOps, Ops};
pub use postprocess::{decode_angle, gaussian_blur, grasps, peaks, wrap_angle, Grasp, Maps, PostParams};
pub use preprocess::{
    inpaint, is_missing, on_image, prepare, prepare_with, resize_bilinear, resize_nearest, CropResize, CropSteps,
    Frame, PrepareError, Prepared,
};
pub use tape::{Gradients, Tape, Value};
pub use ugnet::{Background, ConfidenceNet, Config, Fusion, Heads, Outputs, UNet, UgNet, Variant, WidthHead};
pub use views::{run, Views};
pub use weights::{
    build, config_path, expected_shapes, find_file, load, random_weights, save, WeightsError, DEFAULT_MODEL,
};

/// Runs the network once on prepared input and returns its maps (batch of one): on the CPU
/// through the channels-last fast path, elsewhere through candle's layers.
fn run_once(net: &UgNet, prepared: &Prepared, device: &candle_core::Device) -> candle_core::Result<Maps> {
    use candle_core::Tensor;
    let n = prepared.size;
    if device.is_cpu() {
        let [rgb, depth, conf] = prepared.nhwc();
        return net.forward_nhwc(&rgb, &depth, &conf);
    }
    let rgb = Tensor::from_slice(&prepared.rgb, (1, 3, n, n), device)?;
    let depth = Tensor::from_slice(&prepared.depth, (1, 1, n, n), device)?;
    let mut conf = prepared.raw_depth.clone();
    conf.extend_from_slice(&prepared.valid);
    let conf = Tensor::from_vec(conf, (1, 2, n, n), device)?;
    let out = net.forward(&rgb, &depth, &conf)?;
    let flat = |t: &Tensor| t.flatten_all()?.to_vec1::<f32>();
    let mask = match &out.mask {
        Some(m) => Some(flat(m)?),
        None => None,
    };
    Ok(Maps {
        size: n,
        q: flat(&out.q)?,
        cos: flat(&out.cos)?,
        sin: flat(&out.sin)?,
        width: flat(&out.width)?,
        depth: flat(&out.depth)?,
        mask,
    })
}
