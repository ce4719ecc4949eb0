//! The threads that the custom CPU ops of the encoders (convolutions, `tanh`, the softmax)
//! and the optimizer's in-place passes run their pieces on: candle's own CPU pool, the one
//! its element-wise ops use, so that a step does not keep two pools busy on the same cores
//! (candle's workers spin for a while after each of its ops, and rayon's threads would have
//! to share the cores with that spinning).

use std::mem::MaybeUninit;
use std::sync::Mutex;

use candle_core::WithDType;

/// Below this many elements a buffer is zeroed on the calling thread.
const PARALLEL_ZEROING: usize = 1 << 16;

/// Threads that run the chunks: candle's pool workers and the calling thread.
pub fn threads() -> usize {
    candle_core::utils::barrier_pool().n_workers() + 1
}

/// `f(i, item)` for every item, spread over [`threads`] threads, the results in item order,
/// or the error of the first item (in item order) that failed. `f` must not call `map`
/// itself: candle's pool serves one caller at a time.
pub fn map<I, R, F>(items: Vec<I>, f: F) -> candle_core::Result<Vec<R>>
where
    I: Send,
    R: Send,
    F: Fn(usize, I) -> candle_core::Result<R> + Sync,
{
    let n = items.len();
    if n <= 1 || threads() == 1 {
        return items
            .into_iter()
            .enumerate()
            .map(|(i, x)| f(i, x))
            .collect();
    }
    let slots: Vec<Mutex<Slot<I, R>>> = items
        .into_iter()
        .map(|x| Mutex::new(Slot::Todo(x)))
        .collect();
    candle_core::utils::barrier_pool().execute_chunked(n, |range| {
        for i in range {
            if let Ok(mut slot) = slots[i].lock() {
                if let Slot::Todo(x) = std::mem::replace(&mut *slot, Slot::Running) {
                    *slot = Slot::Done(f(i, x));
                }
            }
        }
    });
    slots
        .into_iter()
        .map(|s| match s.into_inner() {
            Ok(Slot::Done(r)) => r,
            _ => candle_core::bail!("mpn-nn pool: a piece of work did not run"),
        })
        .collect()
}

/// `f(offset, piece)` over `xs` in pieces of `piece` elements on the pool, `offset` being
/// the piece's first index; on the calling thread alone when `xs` is one piece.
pub fn pieces<T: Send>(
    xs: &mut [T],
    piece: usize,
    f: impl Fn(usize, &mut [T]) + Sync,
) -> candle_core::Result<()> {
    let piece = piece.max(1);
    if xs.len() <= piece {
        f(0, xs);
        return Ok(());
    }
    map(xs.chunks_mut(piece).collect(), |i, p| {
        f(i * piece, p);
        Ok(())
    })?;
    Ok(())
}

/// A zeroed vector of `len` elements, zeroed in pieces over [`threads`] threads: the ops'
/// large output and gradient buffers are otherwise zeroed, and their fresh pages faulted
/// in, by the calling thread alone while the others wait.
#[allow(unsafe_code)]
pub fn zeroed<T: WithDType>(len: usize) -> Vec<T> {
    if len < PARALLEL_ZEROING || threads() == 1 {
        return vec![T::zero(); len];
    }
    let mut v: Vec<T> = Vec::with_capacity(len);
    let piece = len.div_ceil(4 * threads());
    let pieces: Vec<&mut [MaybeUninit<T>]> =
        v.spare_capacity_mut()[..len].chunks_mut(piece).collect();
    let filled = map(pieces, |_, p| {
        p.fill(MaybeUninit::new(T::zero()));
        Ok(())
    });
    if filled.is_err() {
        return vec![T::zero(); len];
    }
    // SAFETY: `map` returned Ok, so every piece ran and wrote all of its elements: the
    // first `len` elements of the capacity are initialized.
    unsafe { v.set_len(len) };
    v
}

/// One item of [`map`]: waiting, being worked on, or its result.
enum Slot<I, R> {
    Todo(I),
    Running,
    Done(candle_core::Result<R>),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn map_keeps_order_and_reports_errors() {
        let v = map((0..100).collect(), |i, x: usize| Ok(i * 1000 + x)).unwrap();
        assert_eq!(v, (0..100).map(|i| i * 1001).collect::<Vec<_>>());
        let r = map((0..10).collect(), |_, x: usize| {
            if x == 7 {
                candle_core::bail!("item {x}")
            }
            Ok(x)
        });
        assert!(r.unwrap_err().to_string().contains("item 7"));
    }

    #[test]
    fn pieces_cover_the_slice_once_with_their_offsets() {
        for (len, piece) in [(0, 4), (3, 4), (4, 4), (1001, 64), (5, 0)] {
            let mut v = vec![0usize; len];
            pieces(&mut v, piece, |off, p| {
                for (i, x) in p.iter_mut().enumerate() {
                    *x += off + i + 1;
                }
            })
            .unwrap();
            assert_eq!(v, (1..=len).collect::<Vec<_>>(), "len {len}, piece {piece}");
        }
    }

    #[test]
    fn zeroed_buffers_are_zero_at_every_size() {
        for len in [
            0,
            1,
            1000,
            PARALLEL_ZEROING - 1,
            PARALLEL_ZEROING,
            3 * PARALLEL_ZEROING + 7,
        ] {
            let v: Vec<f32> = zeroed(len);
            assert_eq!(v.len(), len);
            assert!(v.iter().all(|x| x.to_bits() == 0), "len {len}");
        }
    }
}
