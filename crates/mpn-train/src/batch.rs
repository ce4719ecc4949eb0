//! Batches: rows of a [`SplitData`] as normalized tensors on the device, plus the
//! outlier-exposure rows.

use candle_core::{Device, Tensor};

use crate::data::SplitData;
use crate::model::{JointNorm, MpnInput, DOFS};
use crate::{Result, TrainError};

/// A batch's inputs and targets, on the device, in normalized joint space.
pub struct Batch {
    /// Network inputs.
    pub input: MpnInput,
    /// Normalized demonstrations (B, T, 7).
    pub target: Tensor,
    /// Outlier-exposure rows: `2k` inputs, the same `k` scenes with invalid commands
    /// twice (rows `i` and `k + i` are the same observation), or `None`.
    pub invalid: Option<MpnInput>,
}

/// Builds the batch of episodes `idx` from a split.
pub fn make_batch(
    data: &SplitData,
    idx: &[usize],
    norm: &JointNorm,
    dev: &Device,
) -> Result<Batch> {
    let (h, w) = data.hw;
    let (t, l) = (data.steps, data.sentence_len);
    let px = h * w * 3;
    let images: Vec<&[u8]> = idx
        .iter()
        .map(|&i| &data.images[i * px..(i + 1) * px])
        .collect();
    let mut joints = Vec::with_capacity(idx.len() * t * DOFS);
    let mut tokens = Vec::with_capacity(idx.len() * l);
    for &i in idx {
        joints.extend_from_slice(&data.joints[i * t * DOFS..(i + 1) * t * DOFS]);
        tokens.extend_from_slice(&data.tokens[i * l..(i + 1) * l]);
    }
    let b = idx.len();
    let images = mpn_vision::normalize_batch_hwc_u8(&images, h, w, 3, &Default::default(), dev)?;
    let target = norm.normalize(&Tensor::from_vec(joints, (b, t, DOFS), dev)?)?;
    let start = target.narrow(1, 0, 1)?.squeeze(1)?.contiguous()?;
    Ok(Batch {
        input: MpnInput {
            images,
            tokens: Tensor::from_vec(tokens, (b, l), dev)?,
            start,
        },
        target,
        invalid: None,
    })
}

/// [`make_batch`] plus outlier-exposure rows for the first `k` episodes of `idx` (see
/// [`Batch::invalid`]); `k = 0` is `make_batch`. Error when the split has no invalid
/// commands.
pub fn make_batch_with_invalid(
    data: &SplitData,
    idx: &[usize],
    k: usize,
    norm: &JointNorm,
    dev: &Device,
) -> Result<Batch> {
    let mut batch = make_batch(data, idx, norm, dev)?;
    let k = k.min(idx.len());
    if k == 0 {
        return Ok(batch);
    }
    let l = data.sentence_len;
    if data.invalid_tokens.len() != data.len() * l {
        return Err(TrainError::InvalidArgument {
            what: "train.invalid_per_batch",
            message: "the training split has no invalid commands to expose".into(),
        });
    }
    let rows: Vec<usize> = idx[..k].iter().chain(&idx[..k]).copied().collect();
    let mut tokens = Vec::with_capacity(rows.len() * l);
    for &i in &rows {
        tokens.extend_from_slice(&data.invalid_tokens[i * l..(i + 1) * l]);
    }
    let pick = Tensor::from_vec(
        (0..k as u32).chain(0..k as u32).collect::<Vec<u32>>(),
        2 * k,
        dev,
    )?;
    batch.invalid = Some(MpnInput {
        images: batch.input.images.index_select(&pick, 0)?,
        tokens: Tensor::from_vec(tokens, (2 * k, l), dev)?,
        start: batch.input.start.index_select(&pick, 0)?,
    });
    Ok(batch)
}
