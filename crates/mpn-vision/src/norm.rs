//! Image normalisation: interleaved `u8` pixels (`H × W × C`, row-major, as cameras and the
//! `image` crate deliver them) → `f32` tensors `(C, H, W)` / `(B, C, H, W)`.

use crate::{Error, Result};
use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

/// How `u8` pixel values `v ∈ [0, 255]` are mapped to `f32`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Normalization {
    /// `v / 127.5 − 1` ∈ `[−1, 1]` (the default).
    #[default]
    SignedUnit,
    /// `(v / 255 − mean[c]) / std[c]` per channel `c` (e.g. ImageNet statistics).
    MeanStd {
        /// Per-channel mean of `v / 255`.
        mean: Vec<f32>,
        /// Per-channel standard deviation of `v / 255` (all > 0).
        std: Vec<f32>,
    },
}

impl Normalization {
    /// The ImageNet RGB statistics.
    pub fn imagenet() -> Self {
        Self::MeanStd {
            mean: vec![0.485, 0.456, 0.406],
            std: vec![0.229, 0.224, 0.225],
        }
    }

    /// Per-channel `(scale, offset)` with `f = v·scale + offset`.
    fn affine(&self, channels: usize) -> Result<Vec<(f32, f32)>> {
        match self {
            Self::SignedUnit => Ok(vec![(1.0 / 127.5, -1.0); channels]),
            Self::MeanStd { mean, std } => {
                if mean.len() != channels || std.len() != channels {
                    return Err(Error::InvalidConfig {
                        field: "normalization",
                        reason: format!(
                            "mean/std have {}/{} entries for {channels} channels",
                            mean.len(),
                            std.len()
                        ),
                    });
                }
                if let Some(s) = std.iter().find(|s| !(**s > 0.0 && s.is_finite())) {
                    return Err(Error::InvalidConfig {
                        field: "normalization",
                        reason: format!("std must be positive and finite, got {s}"),
                    });
                }
                Ok(mean
                    .iter()
                    .zip(std)
                    .map(|(m, s)| (1.0 / (255.0 * s), -m / s))
                    .collect())
            }
        }
    }
}

/// Normalises a batch of interleaved `u8` images (each `height × width × channels` bytes,
/// row-major, channels last) into one `f32` tensor `(B, channels, height, width)` on `device`.
///
/// Errors: [`Error::PixelBuffer`] for a buffer of the wrong length, [`Error::InvalidConfig`]
/// for `MeanStd` statistics that do not match `channels` or a non-positive std.
pub fn normalize_batch_hwc_u8(
    images: &[&[u8]],
    height: usize,
    width: usize,
    channels: usize,
    norm: &Normalization,
    device: &Device,
) -> Result<Tensor> {
    let aff = norm.affine(channels)?;
    let hw = height * width;
    let expected = hw * channels;
    let mut out = vec![0f32; images.len() * expected];
    for (index, (img, dst)) in images
        .iter()
        .zip(out.chunks_exact_mut(expected.max(1)))
        .enumerate()
    {
        if img.len() != expected {
            return Err(Error::PixelBuffer {
                index,
                expected,
                got: img.len(),
                height,
                width,
                channels,
            });
        }
        for (c, (scale, offset)) in aff.iter().enumerate() {
            let plane = &mut dst[c * hw..(c + 1) * hw];
            for (p, d) in plane.iter_mut().enumerate() {
                *d = f32::from(img[p * channels + c]) * scale + offset;
            }
        }
    }
    if expected == 0 {
        // Zero-sized images: the loop above did not check lengths.
        if let Some((index, img)) = images.iter().enumerate().find(|(_, i)| !i.is_empty()) {
            return Err(Error::PixelBuffer {
                index,
                expected,
                got: img.len(),
                height,
                width,
                channels,
            });
        }
    }
    Ok(Tensor::from_vec(
        out,
        (images.len(), channels, height, width),
        device,
    )?)
}

/// [`normalize_batch_hwc_u8`] for one image: → `(channels, height, width)`.
pub fn normalize_hwc_u8(
    image: &[u8],
    height: usize,
    width: usize,
    channels: usize,
    norm: &Normalization,
    device: &Device,
) -> Result<Tensor> {
    Ok(normalize_batch_hwc_u8(&[image], height, width, channels, norm, device)?.squeeze(0)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signed_unit_maps_extremes_and_reorders_channels() -> Result<()> {
        // 1×2 image, RGB: pixel 0 = (0, 255, 51), pixel 1 = (255, 0, 102).
        let px = [0u8, 255, 51, 255, 0, 102];
        let t = normalize_hwc_u8(&px, 1, 2, 3, &Normalization::SignedUnit, &Device::Cpu)?;
        assert_eq!(t.dims(), &[3, 1, 2]);
        let v = t.flatten_all()?.to_vec1::<f32>()?;
        let want = [
            -1.0,
            1.0,
            1.0,
            -1.0,
            51.0 / 127.5 - 1.0,
            102.0 / 127.5 - 1.0,
        ];
        for (a, b) in v.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{v:?}");
        }
        Ok(())
    }

    #[test]
    fn mean_std_and_errors() -> Result<()> {
        let norm = Normalization::MeanStd {
            mean: vec![0.5],
            std: vec![0.25],
        };
        let t = normalize_hwc_u8(&[255, 0], 1, 2, 1, &norm, &Device::Cpu)?;
        assert_eq!(t.flatten_all()?.to_vec1::<f32>()?, vec![2.0, -2.0]);
        let bad = normalize_batch_hwc_u8(
            &[&[0u8; 6], &[0u8; 5]],
            1,
            2,
            3,
            &Normalization::SignedUnit,
            &Device::Cpu,
        );
        assert!(matches!(
            bad,
            Err(Error::PixelBuffer {
                index: 1,
                expected: 6,
                got: 5,
                ..
            })
        ));
        let wrong_c = normalize_hwc_u8(&[0u8; 6], 1, 2, 3, &norm, &Device::Cpu);
        assert!(matches!(wrong_c, Err(Error::InvalidConfig { .. })));
        Ok(())
    }
}
