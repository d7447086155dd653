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
pub use layers::{max_pool2, upsample2, Conv, LayerCost, Up};
pub use nhwc::{force_kernel, FastConv, FastUp, Kernel, LayerGrads, Nhwc};
pub use ops::{CandleOps, FastOps, Ops};
pub use postprocess::{decode_angle, gaussian_blur, grasps, peaks, wrap_angle, Grasp, InvalidPost, PostParams};
pub use preprocess::{
    inpaint, is_missing, on_image, prepare, prepare_with, resize_bilinear, resize_nearest, CropResize, CropSteps,
    Frame, PrepareError, Prepared,
};
pub use tape::{Gradients, Tape, Value};
pub use ugnet::{
    Background, ConfidenceNet, Config, DoubleConv, Fusion, Heads, Maps, Outputs, UNet, UgNet, Variant, WidthHead,
};
pub use views::{run, Views};
pub use weights::{
    build, config_path, expected_shapes, find_file, load, random_weights, save, WeightsError, DEFAULT_MODEL,
};
