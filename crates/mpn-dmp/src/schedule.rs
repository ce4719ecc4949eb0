//! How the fused op splits a batch into blocks and runs them on candle's CPU thread pool.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock};

use candle_core::Result;

use crate::block;

/// Candle's CPU thread count, read once: rayon's pool, which runs the blocks, is sized once
/// per process too, and reading the count can mean parsing /proc/cpuinfo.
pub(crate) fn threads() -> usize {
    static THREADS: OnceLock<usize> = OnceLock::new();
    *THREADS.get_or_init(|| candle_core::utils::get_num_threads().max(1))
}

/// Batch elements per block for a batch of B with T steps and D DOFs.
pub(crate) fn block_batches(steps: usize, dofs: usize, batch: usize) -> usize {
    if std::env::var_os("RAYON_NUM_THREADS").is_some() {
        block::block_batches(steps, dofs, batch)
    } else {
        // Without RAYON_NUM_THREADS candle re-reads /proc/cpuinfo in every CPU matmul, which
        // costs more than a block's products: one block per thread then.
        batch.div_ceil(threads()).max(1)
    }
}

/// Runs `f(i)` for every block `i < blocks` on candle's thread pool and returns the first
/// error any block reported.
///
/// Blocks are handed out one at a time, so a thread the machine slows down takes fewer of
/// them; `f` must make each block's result independent of the thread that runs it.
pub(crate) fn for_each_block(blocks: usize, f: impl Fn(usize) -> Result<()> + Sync) -> Result<()> {
    let next = AtomicUsize::new(0);
    let failure: Mutex<Option<candle_core::Error>> = Mutex::new(None);
    let work = |_thread: usize| loop {
        let i = next.fetch_add(1, Ordering::Relaxed);
        if i >= blocks {
            break;
        }
        if let Err(e) = f(i) {
            if let Ok(mut slot) = failure.lock() {
                slot.get_or_insert(e);
            }
        }
    };
    candle_core::cpu::kernels::par_for_each(threads().min(blocks).max(1), work);
    match failure.into_inner() {
        Ok(None) => Ok(()),
        Ok(Some(e)) => Err(e),
        Err(_) => candle_core::bail!("dmp-rollout-mse: poisoned error slot"),
    }
}
