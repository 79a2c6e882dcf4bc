//! Per-thread free lists of bulk-array buffers, so each step's decoded messages reuse the memory of the last step's.
//!
//! A coupling step of the quick scene decodes, clones and drops about 2 MB of occupancy arrays
//! on each side of a process pipe. Fresh megabyte vectors each step cost page faults twice
//! (the allocator returns freed memory at the top of its heap to the kernel), which measured
//! about half of process mode's transfer time (README, "Process mode"). Buffers given back
//! here are handed out again by [`take`] on the same thread. Only large buffers are kept, and
//! only a few per element type, so a thread that only drops messages holds a bounded amount.

use std::cell::RefCell;

/// Buffers smaller than this are not kept, bytes (the allocator serves them cheaply).
const MIN_KEPT_BYTES: usize = 64 << 10;
/// Buffers kept per element type and thread (an occupancy holds 8 `u32` and 4 `f64` lists).
const MAX_KEPT: usize = 16;

/// Element types with a per-thread free list.
pub trait PoolElement: Sized + 'static {
    /// Runs `f` on this thread's free list (`None` while the thread is being torn down).
    fn with_pool<R>(f: impl FnOnce(&mut Vec<Vec<Self>>) -> R) -> Option<R>;
}

macro_rules! pool {
    ($t:ty, $name:ident) => {
        thread_local! {
            static $name: RefCell<Vec<Vec<$t>>> = const { RefCell::new(Vec::new()) };
        }
        impl PoolElement for $t {
            fn with_pool<R>(f: impl FnOnce(&mut Vec<Vec<$t>>) -> R) -> Option<R> {
                $name.try_with(|p| p.try_borrow_mut().ok().map(|mut p| f(&mut p))).ok().flatten()
            }
        }
    };
}

pool!(f64, F64S);
pool!(u32, U32S);
pool!(u64, U64S);
pool!(u8, U8S);

/// An empty vector with room for `n` elements. For a large one: the smallest kept buffer that
/// holds `n` without being more than twice that, else a new one with an eighth more room (so a
/// list that grows a little from step to step soon fits a kept buffer again).
pub fn take<T: PoolElement>(n: usize) -> Vec<T> {
    if n * size_of::<T>() < MIN_KEPT_BYTES {
        return Vec::with_capacity(n);
    }
    let kept = T::with_pool(|p| {
        let fits = |i: &usize| (n..=2 * n).contains(&p[*i].capacity());
        let best = (0..p.len()).filter(fits).min_by_key(|&i| p[i].capacity())?;
        Some(p.swap_remove(best))
    });
    match kept.flatten() {
        Some(mut v) => {
            v.clear();
            v
        }
        None => Vec::with_capacity(n + n / 8),
    }
}

/// Gives `v` back for reuse on this thread; it is dropped if small or if the list is full.
pub fn give<T: PoolElement>(v: Vec<T>) {
    if v.capacity() * size_of::<T>() < MIN_KEPT_BYTES {
        return;
    }
    let _ = T::with_pool(|p| {
        if p.len() < MAX_KEPT {
            p.push(v);
        }
    });
}

/// A copy of `src` in a buffer from this thread's free list.
pub fn copy_of<T: PoolElement + Copy>(src: &[T]) -> Vec<T> {
    let mut v = take(src.len());
    v.extend_from_slice(src);
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_given_buffer_comes_back_and_small_ones_are_not_kept() {
        let big: Vec<f64> = Vec::with_capacity(100_000);
        let ptr = big.as_ptr();
        give(big);
        let again: Vec<f64> = take(50_000);
        assert_eq!(again.as_ptr(), ptr, "the kept buffer is reused");
        assert!(again.is_empty() && again.capacity() >= 100_000);
        give(Vec::<f64>::with_capacity(10));
        assert_eq!(f64::with_pool(|p| p.len()), Some(0), "a small buffer is not kept");
        let copy = copy_of(&[1.0, 2.0, 3.0]);
        assert_eq!(copy, [1.0, 2.0, 3.0]);
    }

    #[test]
    fn the_list_is_bounded() {
        for _ in 0..(MAX_KEPT + 5) {
            give(Vec::<u32>::with_capacity(MIN_KEPT_BYTES));
        }
        assert_eq!(u32::with_pool(|p| p.len()), Some(MAX_KEPT));
    }
}
