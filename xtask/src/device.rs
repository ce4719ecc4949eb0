//! `--device cpu|cuda`: where the model's tensors live.

use anyhow::Result;
use candle_core::Device;

/// The tensor device of `train`, `eval`, `run` and `bench`.
#[derive(clap::ValueEnum, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum DeviceArg {
    /// The CPU (the only device of a default build).
    #[default]
    Cpu,
    /// CUDA GPU 0; needs xtask built with `--features cuda`.
    Cuda,
}

impl DeviceArg {
    /// Opens the device; `cuda` without the feature is an error naming the feature.
    pub fn open(self) -> Result<Device> {
        match self {
            Self::Cpu => Ok(Device::Cpu),
            Self::Cuda => {
                anyhow::ensure!(
                    cfg!(feature = "cuda"),
                    "--device cuda: this xtask was built without the `cuda` feature; rebuild with \
                     `cargo run --release -p xtask --features cuda -- …` (needs the CUDA toolkit)"
                );
                Ok(Device::new_cuda(0)?)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_opens_and_cuda_without_the_feature_names_it() {
        assert!(DeviceArg::Cpu.open().unwrap().is_cpu());
        if !cfg!(feature = "cuda") {
            let e = DeviceArg::Cuda.open().unwrap_err().to_string();
            assert!(e.contains("`cuda` feature"), "{e}");
        }
    }
}
