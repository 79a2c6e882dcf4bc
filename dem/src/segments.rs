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
//! pass, which also covers the per-particle closing pass that follows it (`sum_pairs_then`).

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

/// Per-particle slices that a segment's closing pass owns, split with the segments.
pub(crate) trait Split: Sized + Send {
    /// The slices of the first `m` particles and of the rest.
    fn split_at(self, m: usize) -> (Self, Self);
}

/// The closing pass of a segment: called with the segment's first particle, its sums and its
/// own slices once its pairs are summed; returns what the segments reduce with `max_nan`.
pub(crate) trait Close<P>: Sync {
    fn close(&self, m0: usize, acc: &mut [[f64; 6]], own: P) -> f64;
}

/// Sums the forces of all pairs into `acc` (zero on entry) on `threads` segments, updating
/// the springs `xi` and, with `store`, writing every pair force (as the one-thread loop does),
/// and then, in the same task, runs `then` on each segment's particles: their sums are
/// complete once their own pairs and the cross pairs into them are summed, so one fork-join
/// covers the force pass and the per-particle pass that follows it. `then` must not write
/// `inp.kernel.kin` (the other segments read it). Returns the reduction of the segments'
/// results: NaN if any is NaN, else the largest.
pub(crate) fn sum_pairs_then<P: Split, G: Close<P>>(
    inp: Inputs,
    xi: &mut [Vec3],
    acc: &mut [[f64; 6]],
    store: Option<&mut [PairForce]>,
    scratch: &mut SegmentScratch,
    (threads, own, then): (usize, P, &G),
) -> f64 {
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
    let seg = PerSegment { xi, acc, store, own };
    on_segments(0, t, &sc.bounds, &off, seg, &|s, seg: PerSegment<P>| {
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
            Sink { acc: Some(&mut *seg.acc), store: seg.store, base: m0 as u32, end: m1 as u32 };
        lanes::linear_pairs(&inp.kernel, &inp.pairs[p0..p1], seg.xi, &mut sink);
        then.close(m0, seg.acc, seg.own)
    })
}

/// The mutable slices of one segment.
struct PerSegment<'a, P> {
    /// Springs of its pairs.
    xi: &'a mut [Vec3],
    /// Sums of its particles.
    acc: &'a mut [[f64; 6]],
    /// Stored forces of its pairs, if stored.
    store: Option<&'a mut [PairForce]>,
    /// What its closing pass owns.
    own: P,
}

/// Runs `f(s, slices)` for segments `s0..s1` in parallel (rayon::join of halves), splitting
/// the per-pair slices at the segments' pair offsets `off(bounds[s])` and the per-particle
/// slices at `bounds[s]`; reduces the results as [`sum_pairs_then`] says.
fn on_segments<P, F>(
    s0: usize,
    s1: usize,
    bounds: &[usize],
    off: &(impl Fn(usize) -> usize + Sync),
    seg: PerSegment<P>,
    f: &F,
) -> f64
where
    P: Split,
    F: Fn(usize, PerSegment<P>) -> f64 + Sync,
{
    if s1 - s0 == 1 {
        return f(s0, seg);
    }
    let mid = (s0 + s1) / 2;
    let cut = off(bounds[mid]) - off(bounds[s0]);
    let m = bounds[mid] - bounds[s0];
    let (xl, xr) = seg.xi.split_at_mut(cut);
    let (al, ar) = seg.acc.split_at_mut(m);
    let (ol, or) = seg.own.split_at(m);
    let (sl, sr) = match seg.store {
        Some(st) => {
            let (l, r) = st.split_at_mut(cut);
            (Some(l), Some(r))
        }
        None => (None, None),
    };
    let (a, b) = rayon::join(
        || on_segments(s0, mid, bounds, off, PerSegment { xi: xl, acc: al, store: sl, own: ol }, f),
        || on_segments(mid, s1, bounds, off, PerSegment { xi: xr, acc: ar, store: sr, own: or }, f),
    );
    if a.is_nan() || b.is_nan() { f64::NAN } else { a.max(b) }
}

impl Split for () {
    fn split_at(self, _: usize) -> ((), ()) {
        ((), ())
    }
}

/// No closing pass (the force pass alone).
pub(crate) struct NoClose;

impl Close<()> for NoClose {
    fn close(&self, _: usize, _: &mut [[f64; 6]], _: ()) -> f64 {
        0.0
    }
}
