//! The process's allocator: mimalloc, told never to return freed memory to the OS.
//!
//! Tensor buffers of the same sizes are allocated and freed every training step and every
//! evaluation batch. glibc returns large blocks to the OS at once; mimalloc by default
//! returns ("purges") freed pages after a delay, and the next step faults them back in,
//! the kernel zeroing each (huge) page first. With purging off, the process keeps its peak
//! footprint mapped and the steady state has no page faults (docs/performance.md has the
//! measured counts).

/// The global allocator of every xtask subcommand.
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// `mi_option_purge_delay` of the vendored mimalloc's `mi_option_e` (its 16th entry);
/// `libmimalloc-sys` does not name it. The test below pins the index to the option's
/// documented default, so a mimalloc update that renumbers the enum fails it.
const PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Turns purging off (a delay of −1 ms means never). Process-wide; `main` calls it first.
pub fn keep_freed_pages() {
    // SAFETY: `mi_option_set` takes two plain integers and only stores the value in
    // mimalloc's option table; `main` calls it before any other thread exists, as the
    // function's "not thread safe" note asks.
    #[allow(unsafe_code)]
    unsafe {
        libmimalloc_sys::mi_option_set(PURGE_DELAY, -1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_purge_delay_index_names_the_purge_delay() {
        // SAFETY: reads one option by index; the test thread is the only caller here.
        #[allow(unsafe_code)]
        let default = unsafe { libmimalloc_sys::mi_option_get(PURGE_DELAY) };
        // mimalloc's documented default purge delay, in milliseconds (unless overridden
        // through MIMALLOC_PURGE_DELAY in the environment).
        let want = std::env::var("MIMALLOC_PURGE_DELAY")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(1000);
        assert_eq!(default, want);
    }
}
