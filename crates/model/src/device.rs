//! Where the network runs: a device named in a parameter (`auto`, `cpu`, `cuda`, `cuda:N`).

use candle_core::Device;

/// Why a named device cannot be used.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DeviceError {
    /// The name is none of the known ones.
    #[error("unknown device '{0}': one of auto, cpu, cuda, cuda:N")]
    Unknown(String),
    /// A GPU was asked of a build without CUDA.
    #[error("device '{0}' needs a build with CUDA: cargo build --release -p ugrasp --features cuda (needs the CUDA toolkit); or use device=cpu")]
    NotBuilt(String),
    /// CUDA is built in but the GPU cannot be opened.
    #[error("device '{name}' cannot be opened: {reason}")]
    Open {
        /// The device asked for.
        name: String,
        /// What CUDA said.
        reason: String,
    },
}

/// What a device name asks for, before any GPU is touched.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceChoice {
    /// The first GPU when the build has CUDA and one is there, else the CPU.
    Auto,
    /// The CPU (the channels-last fast path).
    Cpu,
    /// The GPU of this ordinal.
    Cuda(usize),
}

impl DeviceChoice {
    /// Parses `auto`, `cpu`, `cuda` (GPU 0) or `cuda:N`.
    pub fn parse(name: &str) -> Result<Self, DeviceError> {
        match name.trim() {
            "auto" => Ok(Self::Auto),
            "cpu" => Ok(Self::Cpu),
            "cuda" => Ok(Self::Cuda(0)),
            other => other
                .strip_prefix("cuda:")
                .and_then(|n| n.parse().ok())
                .map(Self::Cuda)
                .ok_or_else(|| DeviceError::Unknown(name.to_string())),
        }
    }

    /// Checks what can be checked without opening a GPU: a GPU asked of a build without CUDA.
    pub fn check(self, name: &str) -> Result<Self, DeviceError> {
        match self {
            Self::Cuda(_) if !candle_core::utils::cuda_is_available() => Err(DeviceError::NotBuilt(name.to_string())),
            other => Ok(other),
        }
    }

    /// Opens the device.
    pub fn open(self) -> Result<Device, DeviceError> {
        match self {
            Self::Cpu => Ok(Device::Cpu),
            // Auto never fails: without a usable GPU it is the CPU.
            Self::Auto if candle_core::utils::cuda_is_available() => Ok(Device::new_cuda(0).unwrap_or(Device::Cpu)),
            Self::Auto => Ok(Device::Cpu),
            Self::Cuda(n) => {
                let name = format!("cuda:{n}");
                self.check(&name)?;
                Device::new_cuda(n).map_err(|e| DeviceError::Open { name, reason: e.to_string() })
            }
        }
    }
}

/// Opens the device a parameter names.
pub fn open_device(name: &str) -> Result<Device, DeviceError> {
    DeviceChoice::parse(name)?.open()
}

/// A short description of a device for logs and reports: `cpu` or `cuda:N`.
pub fn device_name(device: &Device) -> String {
    match device.location() {
        candle_core::DeviceLocation::Cpu => "cpu".into(),
        candle_core::DeviceLocation::Cuda { gpu_id } => format!("cuda:{gpu_id}"),
        candle_core::DeviceLocation::Metal { gpu_id } => format!("metal:{gpu_id}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_and_bad_ones_say_what_is_accepted() {
        assert_eq!(DeviceChoice::parse("cpu"), Ok(DeviceChoice::Cpu));
        assert_eq!(DeviceChoice::parse("auto"), Ok(DeviceChoice::Auto));
        assert_eq!(DeviceChoice::parse("cuda"), Ok(DeviceChoice::Cuda(0)));
        assert_eq!(DeviceChoice::parse("cuda:3"), Ok(DeviceChoice::Cuda(3)));
        for bad in ["gpu", "cuda:", "cuda:x", "CPU", ""] {
            let err = DeviceChoice::parse(bad).unwrap_err().to_string();
            assert!(err.contains("one of auto, cpu, cuda, cuda:N"), "{bad}: {err}");
        }
    }

    #[test]
    fn the_cpu_and_auto_always_open() {
        assert_eq!(device_name(&open_device("cpu").unwrap()), "cpu");
        let auto = open_device("auto").unwrap();
        if !candle_core::utils::cuda_is_available() {
            assert_eq!(device_name(&auto), "cpu");
        }
    }

    #[cfg(not(feature = "cuda"))]
    #[test]
    fn a_gpu_without_cuda_built_in_names_the_feature() {
        let err = open_device("cuda:1").unwrap_err();
        assert_eq!(err, DeviceError::NotBuilt("cuda:1".into()));
        assert!(err.to_string().contains("--features cuda"), "{err}");
        assert!(DeviceChoice::parse("cuda").unwrap().check("cuda").is_err());
    }
}
