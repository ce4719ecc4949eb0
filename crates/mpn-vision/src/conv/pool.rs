//! The threads the ops' chunks run on: candle's own CPU pool, the one its element-wise ops
//! use, so that a step does not keep two pools busy on the same cores (candle's workers
//! spin for a while after each of its ops, and rayon's threads would have to share the
//! cores with that spinning).

use std::sync::Mutex;

/// Threads that run the chunks: candle's pool workers and the calling thread.
pub(super) fn threads() -> usize {
    candle_core::utils::barrier_pool().n_workers() + 1
}

/// `f(i, item)` for every item, spread over [`threads`] threads, the results in item order;
/// the first error wins (the other items still run).
pub(super) fn map<I, R, F>(items: Vec<I>, f: F) -> candle_core::Result<Vec<R>>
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
            _ => candle_core::bail!("mpn-conv: a chunk did not run"),
        })
        .collect()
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
}
