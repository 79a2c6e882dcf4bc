//! Linear-law pair forces summed per particle on several threads, in the one-thread order.
//!
//! The particles are split into as many contiguous segments as there are threads, with about
//! the same number of pairs each (pairs are sorted by their first particle, so each segment
//! owns a contiguous run of pairs). A thread sums its own pairs straight into its own slice of
//! the accumulator, as the one-thread loop does, except for the second particle of a pair that
//! lies in a later segment. Those "cross" pairs (a thin layer at each boundary of the spatial
//! order, plus the periodic wrap) are evaluated again by the segment of their second particle,
//! first thing, on a copy of their spring taken before the step: the same inputs, so the same
//! bits. For every particle the additions thus come in pair order, as on one thread, and the
//! sums are bitwise the same for any thread count; no per-pair buffer is written and gathered
//! again (the cost of the chunked path of `solver.rs`), and there is one fork-join per force
//! pass.

use crate::Vec3;
use crate::forces;
use crate::lanes::{self, Kernel, Sink};
use crate::neighbor::PairForce;

/// The segment plan and its scratch (made at the first force pass after a neighbour rebuild or
/// a change of thread count; kept across sub-steps).
#[derive(Debug, Clone, Default)]
pub(crate) struct SegmentScratch {
    /// Thread count the plan is for (0: no plan).
    threads: usize,
    /// Particle bounds of the segments: segment t is `bounds[t]..bounds[t + 1]`.
    bounds: Vec<usize>,
    /// Cross pairs by the segment of their second particle, in pair order: those of segment
    /// t are `cross[cross_off[t]..cross_off[t + 1]]`.
    cross: Vec<u32>,
    cross_off: Vec<usize>,
    /// The springs of the cross pairs at the start of the force pass.
    xi_cross: Vec<Vec3>,
}

impl SegmentScratch {
    /// Forgets the plan (the pair list changed).
    pub(crate) fn invalidate(&mut self) {
        self.threads = 0;
    }

    /// Plans `t` segments of the `n` particles for `pairs` (with `first_off`).
    fn plan(&mut self, pairs: &[[u32; 2]], first_off: &[u32], n: usize, t: usize) {
        let np = pairs.len();
        let b = &mut self.bounds;
        b.clear();
        b.push(0);
        for s in 1..t {
            // The first particle whose pairs start at or after s/t of the list.
            let target = (np * s / t) as u32;
            let m = first_off.partition_point(|&o| o < target).min(n);
            b.push(m.max(b[s - 1]));
        }
        b.push(n);
        let seg = |i: u32| b.partition_point(|&m| m <= i as usize) - 1;
        let off = &mut self.cross_off;
        off.clear();
        off.resize(t + 1, 0);
        for &[a, bb] in pairs {
            let sb = seg(bb);
            if sb != seg(a) {
                off[sb + 1] += 1;
            }
        }
        for s in 0..t {
            off[s + 1] += off[s];
        }
        self.cross.clear();
        self.cross.resize(off[t], 0);
        let mut fill = off[..t].to_vec();
        for (k, &[a, bb]) in pairs.iter().enumerate() {
            let sb = seg(bb);
            if sb != seg(a) {
                self.cross[fill[sb]] = k as u32;
                fill[sb] += 1;
            }
        }
        self.xi_cross.resize(off[t], Vec3::zeros());
        self.threads = t;
    }
}

/// The shared inputs of the segmented sums.
#[derive(Clone, Copy)]
pub(crate) struct Inputs<'a> {
    /// The pair kernel's inputs.
    pub kernel: Kernel<'a>,
    /// The Verlet pairs, sorted.
    pub pairs: &'a [[u32; 2]],
    /// `first_off[i]..first_off[i + 1]`: the pairs whose first particle is i (n + 1 entries).
    pub first_off: &'a [u32],
}

/// Sums the forces of all pairs into `acc` (zero on entry) on `threads` segments, updating
/// the springs `xi` and, with `store`, writing every pair force (as the one-thread loop does).
pub(crate) fn sum_pairs(
    inp: Inputs,
    xi: &mut [Vec3],
    acc: &mut [[f64; 6]],
    store: Option<&mut [PairForce]>,
    scratch: &mut SegmentScratch,
    threads: usize,
) {
    let n = acc.len();
    debug_assert!(xi.len() == inp.pairs.len() && inp.first_off.len() == n + 1);
    debug_assert!(store.as_ref().is_none_or(|s| s.len() == inp.pairs.len()));
    let t = threads.clamp(1, n.max(1));
    if scratch.threads != t {
        scratch.plan(inp.pairs, inp.first_off, n, t);
    }
    for (x, &k) in scratch.xi_cross.iter_mut().zip(&scratch.cross) {
        *x = xi[k as usize];
    }
    let sc = &*scratch;
    let off = |m: usize| inp.first_off[m] as usize;
    on_segments(0, t, &sc.bounds, &off, PerSegment { xi, acc, store }, &|s, seg: PerSegment| {
        let (m0, m1) = (sc.bounds[s], sc.bounds[s + 1]);
        // The cross pairs into this segment, on their saved springs: the second particle's
        // share, which in pair order comes before any pair of this segment.
        for j in sc.cross_off[s]..sc.cross_off[s + 1] {
            let [a, b] = inp.pairs[sc.cross[j] as usize];
            let mut x = sc.xi_cross[j];
            let kn = &inp.kernel;
            let (ka, kb) = (&kn.kin[a as usize], &kn.kin[b as usize]);
            let pf = forces::ball_pair_kin(
                kn.law, ka, kb, &kn.half, &kn.len, &mut x, kn.dt_hist, kn.num,
            );
            lanes::add_second(&mut seg.acc[b as usize - m0], &pf);
        }
        let (p0, p1) = (off(m0), off(m1));
        let mut sink =
            Sink { acc: Some(seg.acc), store: seg.store, base: m0 as u32, end: m1 as u32 };
        lanes::linear_pairs(&inp.kernel, &inp.pairs[p0..p1], seg.xi, &mut sink);
    });
}

/// The mutable slices of one segment.
struct PerSegment<'a> {
    /// Springs of its pairs.
    xi: &'a mut [Vec3],
    /// Sums of its particles.
    acc: &'a mut [[f64; 6]],
    /// Stored forces of its pairs, if stored.
    store: Option<&'a mut [PairForce]>,
}

/// Runs `f(s, slices)` for segments `s0..s1` in parallel (rayon::join of halves), splitting
/// the per-pair slices at the segments' pair offsets `off(bounds[s])` and the per-particle
/// slice at `bounds[s]`.
fn on_segments<F>(
    s0: usize,
    s1: usize,
    bounds: &[usize],
    off: &(impl Fn(usize) -> usize + Sync),
    seg: PerSegment,
    f: &F,
) where
    F: Fn(usize, PerSegment) + Sync,
{
    if s1 - s0 == 1 {
        f(s0, seg);
        return;
    }
    let mid = (s0 + s1) / 2;
    let cut = off(bounds[mid]) - off(bounds[s0]);
    let (xl, xr) = seg.xi.split_at_mut(cut);
    let (al, ar) = seg.acc.split_at_mut(bounds[mid] - bounds[s0]);
    let (sl, sr) = match seg.store {
        Some(st) => {
            let (l, r) = st.split_at_mut(cut);
            (Some(l), Some(r))
        }
        None => (None, None),
    };
    rayon::join(
        || on_segments(s0, mid, bounds, off, PerSegment { xi: xl, acc: al, store: sl }, f),
        || on_segments(mid, s1, bounds, off, PerSegment { xi: xr, acc: ar, store: sr }, f),
    );
}
