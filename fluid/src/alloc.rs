//! An opt-in global allocator that staggers large blocks across the 4 KiB page (no 4K aliasing).
//!
//! The system allocator serves every large block (glibc: 128 KiB and up, at first) with a
//! fresh `mmap`, so every field array of a solver starts at the same offset in its page (16
//! bytes). The momentum pass then stores H(i) while it loads u at i − 1, i ± row, i ± plane from
//! arrays whose addresses agree in their low 12 bits, and the CPU takes each such load for one
//! that may depend on the store in flight ("4K aliasing"): on this project's AMD EPYC VM the
//! sheet-flow momentum pass at 128³ ran 1.7× slower in a fresh process than in one whose
//! arrays happened to come from the heap. [`StaggeredAlloc`] gives each block of 1 MiB or more
//! a different offset (a multiple of 64 bytes, cycling through 63 values), at the cost of one
//! page per block. Programs opt in:
//!
//! ```ignore
//! #[global_allocator]
//! static ALLOC: fluid::StaggeredAlloc = fluid::StaggeredAlloc::new();
//! ```
//!
//! `cosim` and `cargo bench -p fluid` do. Results do not depend on it (only addresses change).

// The one module of the crate with `unsafe`: a `GlobalAlloc` is an unsafe trait by definition.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Blocks of at least this many bytes are staggered.
const LARGE: usize = 1 << 20;
/// Extra bytes per staggered block (the offset is below it).
const PAD: usize = 4096;
/// Offsets are `64 + (k · STEP) mod (PAD − 64)` for the k-th block: multiples of 64 in
/// [64, 4096), all 63 of them before one repeats (gcd(320, 4032) = 64).
const STEP: usize = 320;
/// Largest alignment served with an offset (offsets are multiples of 64).
const MAX_ALIGN: usize = 64;

/// The system allocator, with large blocks at staggered page offsets (see the module docs).
#[derive(Debug)]
pub struct StaggeredAlloc {
    next: AtomicUsize,
}

impl StaggeredAlloc {
    /// A new allocator (for a `#[global_allocator]` static).
    pub const fn new() -> Self {
        Self { next: AtomicUsize::new(0) }
    }

    /// The offset of the next large block, bytes.
    fn offset(&self) -> usize {
        let k = self.next.fetch_add(1, Ordering::Relaxed);
        64 + (k % 63) * STEP % (PAD - 64)
    }
}

impl Default for StaggeredAlloc {
    fn default() -> Self {
        Self::new()
    }
}

/// Whether a block of `size` bytes and alignment `align` is staggered.
fn staggered(size: usize, align: usize) -> bool {
    size >= LARGE && align <= MAX_ALIGN
}

/// The underlying block of a staggered one.
///
/// # Safety
/// `size + PAD` must not overflow `isize` and `align` must be a power of two (true of any
/// layout the caller was handed, since `size` fits and `PAD` is small).
unsafe fn padded(size: usize, align: usize) -> Layout {
    // SAFETY: see the function's contract.
    unsafe { Layout::from_size_align_unchecked(size + PAD, align) }
}

/// Places a staggered block at `off` in the underlying block `base` (null stays null) and
/// records the offset in the 8 bytes before it.
///
/// # Safety
/// `base` is null or the start of a block of at least `off + 8` bytes aligned to 8.
unsafe fn place(base: *mut u8, off: usize) -> *mut u8 {
    if base.is_null() {
        return base;
    }
    // SAFETY: `off` ≥ 64 and < PAD, inside the block; `off` is a multiple of 64, so the
    // header slot `p − 8` is aligned for `usize` and inside the block too.
    unsafe {
        let p = base.add(off);
        (p as *mut usize).sub(1).write(off);
        p
    }
}

/// The offset recorded before the staggered block `p`.
///
/// # Safety
/// `p` was returned by [`place`].
unsafe fn offset_of(p: *mut u8) -> usize {
    // SAFETY: `place` wrote it there.
    unsafe { (p as *const usize).sub(1).read() }
}

// SAFETY: every block handed out is inside a live block of `System` of the same alignment and
// at least the requested size (the offset is below PAD, the extra size), and is returned to
// `System` with the layout it was taken with (size + PAD, same alignment).
unsafe impl GlobalAlloc for StaggeredAlloc {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if !staggered(l.size(), l.align()) {
            // SAFETY: the caller's contract.
            return unsafe { System.alloc(l) };
        }
        // SAFETY: `place` gets a block of size + PAD > off + 8 bytes, aligned to ≥ 8.
        unsafe { place(System.alloc(padded(l.size(), l.align())), self.offset()) }
    }

    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        if !staggered(l.size(), l.align()) {
            // SAFETY: the caller's contract.
            return unsafe { System.alloc_zeroed(l) };
        }
        // SAFETY: as in `alloc` (the header lands in the padding, before the zeroed data).
        unsafe { place(System.alloc_zeroed(padded(l.size(), l.align())), self.offset()) }
    }

    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        if !staggered(l.size(), l.align()) {
            // SAFETY: the caller's contract.
            return unsafe { System.dealloc(p, l) };
        }
        // SAFETY: `p` came from `alloc`/`realloc` of this allocator with this layout.
        unsafe { System.dealloc(p.sub(offset_of(p)), padded(l.size(), l.align())) }
    }

    unsafe fn realloc(&self, p: *mut u8, l: Layout, new_size: usize) -> *mut u8 {
        let (old_big, new_big) = (staggered(l.size(), l.align()), staggered(new_size, l.align()));
        if !old_big && !new_big {
            // SAFETY: the caller's contract.
            return unsafe { System.realloc(p, l, new_size) };
        }
        if old_big && new_big {
            // SAFETY: the underlying block moves with its header and data at the same offset.
            unsafe {
                let off = offset_of(p);
                let base = System.realloc(p.sub(off), padded(l.size(), l.align()), new_size + PAD);
                return if base.is_null() { base } else { base.add(off) };
            }
        }
        // Crossing the threshold: a new block, a copy, and the old block freed.
        // SAFETY: `new_size` with the old alignment is a valid layout (the caller's contract);
        // both blocks are live for the copy of the smaller size.
        unsafe {
            let new_l = Layout::from_size_align_unchecked(new_size, l.align());
            let q = self.alloc(new_l);
            if !q.is_null() {
                std::ptr::copy_nonoverlapping(p, q, l.size().min(new_size));
                self.dealloc(p, l);
            }
            q
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Large blocks get distinct page offsets, keep their contents through growth, shrinkage
    /// and crossings of the threshold, and small blocks pass through.
    #[test]
    fn staggers_large_blocks_and_keeps_contents() {
        let a = StaggeredAlloc::new();
        let l = Layout::array::<f64>(1 << 18).expect("layout"); // 2 MiB
        // SAFETY: layouts are valid and non-zero; every block is freed with its layout.
        unsafe {
            let ps: Vec<*mut u8> = (0..5).map(|_| a.alloc_zeroed(l)).collect();
            let offs: Vec<usize> = ps.iter().map(|&p| p as usize % 4096).collect();
            for (i, o) in offs.iter().enumerate() {
                assert!(offs[..i].iter().all(|q| q != o), "page offsets repeat: {offs:?}");
            }
            let p = ps[0] as *mut f64;
            assert!((0..1 << 18).all(|i| *p.add(i) == 0.0), "zeroed");
            for i in 0..1 << 18 {
                *p.add(i) = i as f64;
            }
            // Grow (big → big), shrink across the threshold (big → small), grow back.
            let p2 = a.realloc(ps[0], l, 2 * l.size()) as *mut f64;
            assert!((0..1 << 18).all(|i| *p2.add(i) == i as f64), "grown");
            let l2 = Layout::array::<f64>(1 << 19).expect("layout");
            let p3 = a.realloc(p2 as *mut u8, l2, 4096) as *mut f64;
            assert!((0..512).all(|i| *p3.add(i) == i as f64), "shrunk below the threshold");
            let l3 = Layout::from_size_align(4096, 8).expect("layout");
            let p4 = a.realloc(p3 as *mut u8, l3, l.size()) as *mut f64;
            assert!((0..512).all(|i| *p4.add(i) == i as f64), "grown across the threshold");
            a.dealloc(p4 as *mut u8, l);
            for &q in &ps[1..] {
                a.dealloc(q, l);
            }
            let small = Layout::from_size_align(100, 8).expect("layout");
            let s = a.alloc(small);
            assert!(!s.is_null());
            a.dealloc(s, small);
        }
    }
}
