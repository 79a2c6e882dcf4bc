//! The linear-law ball–ball kernel for eight pairs at once, branch-free in lanes: the same
//! operations in the same order as [`forces::ball_pair_kin`], so the same bits.
//!
//! A settled bed has about 4.2 Verlet pairs per particle of which 2.6 touch. The scalar kernel
//! spends its time on unpredictable branches (in contact or not, sliding or sticking) and on
//! one long chain of square roots and divisions per pair. Here every lane computes both sides
//! of each branch and selects, eight pairs at a time in pairs of AVX registers (two independent
//! chains in flight). IEEE-754 addition, multiplication, division and square root are correctly
//! rounded in every lane and nothing is fused, so the lanes reproduce the scalar results bit for
//! bit (the test below checks it, and `seed_bed_steps` prints the same state checksum).
//!
//! The one path left scalar is the release band of a pair just outside contact (rare: it needs
//! a gap below |v_n|Δt/2); a lane that may be in it is recomputed by the scalar kernel. CPUs
//! without AVX2 (and other architectures) run the scalar kernel.

use crate::Vec3;
use crate::forces::{self, Kin, Linear, Numerics};
use crate::neighbor::PairForce;

/// What the linear ball–ball kernel reads besides the pairs and their springs.
#[derive(Clone, Copy)]
pub(crate) struct Kernel<'a> {
    /// The law's constants.
    pub law: &'a Linear,
    /// The packed records of all particles.
    pub kin: &'a [Kin],
    /// Half the box along each periodic axis (infinite otherwise), m.
    pub half: [f64; 3],
    /// The box along each axis, m.
    pub len: [f64; 3],
    /// Sub-step of the spring update, s.
    pub dt_hist: f64,
    /// Numerical options.
    pub num: Numerics,
}

/// Where pair forces go, in pair order: summed per particle (−f and ta on the first, +f and tb
/// on the second) and/or stored per pair.
pub(crate) struct Sink<'a> {
    /// Per-particle sums (force, torque), or none.
    pub acc: Option<&'a mut [[f64; 6]]>,
    /// Per-pair forces (indexed like the pairs handed to the kernel), or none.
    pub store: Option<&'a mut [PairForce]>,
    /// Particle `i` sums into `acc[i - base]`.
    pub base: u32,
    /// The second particle of a pair is summed only if below `end` (a later segment's pair
    /// is summed there; see `segments.rs`).
    pub end: u32,
}

impl Sink<'_> {
    /// Takes the force `pf` of pair `k`, `[a, b]`, skipping it if it does not touch (for laws
    /// whose torques need not vanish with the force).
    #[inline(always)]
    pub(crate) fn put_touching(&mut self, pr: [u32; 2], k: usize, pf: &PairForce) {
        if let Some(st) = self.store.as_deref_mut() {
            st[k] = *pf;
        }
        if let Some(acc) = self.acc.as_deref_mut()
            && crate::solver::touches(pf)
        {
            add(acc, pr, pf, self.base, self.end);
        }
    }

    /// Takes the force `pf` of pair `k`, `[a, b]` (linear law: see the comment inside).
    #[inline(always)]
    pub(crate) fn put(&mut self, [a, b]: [u32; 2], k: usize, pf: &PairForce) {
        if let Some(st) = self.store.as_deref_mut() {
            st[k] = *pf;
        }
        // Pairs out of contact are added too, without a branch. Under the linear law a pair
        // with zero force has ±0 torques (n × f scaled), and a sum that starts at +0 is left
        // bitwise unchanged by adding ±0 (it is never −0 itself: x + y is −0 only when both
        // are), so the sums equal those that skip such pairs (`solver::touches`, as the
        // gathered sums of more threads do).
        if let Some(acc) = self.acc.as_deref_mut() {
            add(acc, [a, b], pf, self.base, self.end);
        }
    }
}

/// Adds the pair force `pf` of `[a, b]` to the per-particle sums `acc` (particle i at
/// `i - base`; `b` only if below `end`).
#[inline(always)]
fn add(acc: &mut [[f64; 6]], [a, b]: [u32; 2], pf: &PairForce, base: u32, end: u32) {
    let s = &mut acc[(a - base) as usize];
    s[0] -= pf.f.x;
    s[1] -= pf.f.y;
    s[2] -= pf.f.z;
    s[3] += pf.ta.x;
    s[4] += pf.ta.y;
    s[5] += pf.ta.z;
    if b < end {
        add_second(&mut acc[(b - base) as usize], pf);
    }
}

/// Adds the second particle's share of the pair force `pf` (+f, tb) to its sums `s`.
#[inline(always)]
pub(crate) fn add_second(s: &mut [f64; 6], pf: &PairForce) {
    s[0] += pf.f.x;
    s[1] += pf.f.y;
    s[2] += pf.f.z;
    s[3] += pf.tb.x;
    s[4] += pf.tb.y;
    s[5] += pf.tb.z;
}

/// The scalar kernel over `pairs`, handing each force to `out` in pair order as pair `k0 + k`.
#[inline(always)]
fn pairs_scalar(kn: &Kernel, k0: usize, pairs: &[[u32; 2]], xi: &mut [Vec3], out: &mut Sink) {
    let (l, kin, half, len, dt_hist, num) = (kn.law, kn.kin, &kn.half, &kn.len, kn.dt_hist, kn.num);
    for (k, (&[a, b], x)) in pairs.iter().zip(xi.iter_mut()).enumerate() {
        let pf = forces::ball_pair_kin(
            l,
            &kin[a as usize],
            &kin[b as usize],
            half,
            len,
            x,
            dt_hist,
            num,
        );
        out.put([a, b], k0 + k, &pf);
    }
}

#[cfg(target_arch = "x86_64")]
mod avx {
    //! The AVX2 batches (x86-64 only).

    use std::ops::{Add, Div, Mul, Neg, Sub};

    use std::arch::x86_64::*;

    use super::{Kernel, Sink};
    use crate::Vec3;
    use crate::forces::{self, Kin};
    use crate::neighbor::PairForce;

    /// Lanes per batch: two AVX registers per quantity, so that two independent chains of
    /// square roots and divisions are in flight (one batch is latency-bound).
    const L: usize = 8;

    /// Proof that this CPU has AVX2: made only by [`Avx2::detect`], and needed to make an [`F`],
    /// so every AVX instruction below runs on a CPU that has it.
    #[derive(Clone, Copy)]
    pub(super) struct Avx2(());

    impl Avx2 {
        pub(super) fn detect() -> Option<Avx2> {
            std::arch::is_x86_feature_detected!("avx2").then_some(Avx2(()))
        }
    }

    /// Eight `f64`, one per pair, in two AVX registers.
    #[derive(Clone, Copy)]
    struct F(__m256d, __m256d);

    /// Eight comparison results (all bits set where true).
    #[derive(Clone, Copy)]
    struct M(__m256d, __m256d);

    // SAFETY (every `unsafe` block of this module): the blocks only call AVX intrinsics on values
    // of type `F` or `M`, or on `Kin` records in bounds, and an `F` exists only after an `Avx2`
    // token was made, i.e. on a CPU with AVX2 (see `Avx2::detect`).

    macro_rules! lanewise {
        ($tr:ident, $f:ident, $intr:ident) => {
            impl $tr for F {
                type Output = F;
                #[inline(always)]
                fn $f(self, o: F) -> F {
                    #[allow(unsafe_code)]
                    unsafe {
                        F($intr(self.0, o.0), $intr(self.1, o.1))
                    }
                }
            }
        };
    }
    lanewise!(Add, add, _mm256_add_pd);
    lanewise!(Sub, sub, _mm256_sub_pd);
    lanewise!(Mul, mul, _mm256_mul_pd);
    lanewise!(Div, div, _mm256_div_pd);

    /// IEEE comparisons, false on NaN (ordered, quiet), as the scalar `>`, `>=`, `<` and `<=`.
    macro_rules! compare {
        ($f:ident, $pred:ident) => {
            #[inline(always)]
            fn $f(self, o: F) -> M {
                #[allow(unsafe_code)]
                unsafe {
                    M(_mm256_cmp_pd::<$pred>(self.0, o.0), _mm256_cmp_pd::<$pred>(self.1, o.1))
                }
            }
        };
    }

    impl Neg for F {
        type Output = F;
        #[inline(always)]
        fn neg(self) -> F {
            #[allow(unsafe_code)]
            unsafe {
                let m = _mm256_set1_pd(-0.0);
                F(_mm256_xor_pd(self.0, m), _mm256_xor_pd(self.1, m))
            }
        }
    }

    impl F {
        #[inline(always)]
        fn splat(_: Avx2, x: f64) -> F {
            #[allow(unsafe_code)]
            unsafe {
                F(_mm256_set1_pd(x), _mm256_set1_pd(x))
            }
        }
        /// Lane k = `f(k)` (scalar loads straight into the registers: no round trip through a
        /// stack array, whose scalar stores a vector load cannot forward).
        #[inline(always)]
        fn from_fn(_: Avx2, f: impl Fn(usize) -> f64) -> F {
            #[allow(unsafe_code)]
            unsafe {
                F(_mm256_set_pd(f(3), f(2), f(1), f(0)), _mm256_set_pd(f(7), f(6), f(5), f(4)))
            }
        }
        #[inline(always)]
        fn sqrt(self) -> F {
            #[allow(unsafe_code)]
            unsafe {
                F(_mm256_sqrt_pd(self.0), _mm256_sqrt_pd(self.1))
            }
        }
        #[inline(always)]
        fn abs(self) -> F {
            #[allow(unsafe_code)]
            unsafe {
                let m = _mm256_set1_pd(-0.0);
                F(_mm256_andnot_pd(m, self.0), _mm256_andnot_pd(m, self.1))
            }
        }
        #[inline(always)]
        fn lanes(self) -> [f64; L] {
            let mut a = [0.0; L];
            #[allow(unsafe_code)]
            unsafe {
                _mm256_storeu_pd(a.as_mut_ptr(), self.0);
                _mm256_storeu_pd(a.as_mut_ptr().add(4), self.1);
            }
            a
        }
        compare!(gt, _CMP_GT_OQ);
        compare!(ge, _CMP_GE_OQ);
        compare!(lt, _CMP_LT_OQ);
        compare!(le, _CMP_LE_OQ);
    }

    impl M {
        /// Whether every lane is true.
        #[inline(always)]
        fn all(self) -> bool {
            self.bits() == (1 << L) - 1
        }
        /// Whether no lane is true.
        #[inline(always)]
        fn none(self) -> bool {
            self.bits() == 0
        }
        /// `self` and not `o`.
        #[inline(always)]
        fn but_not(self, o: M) -> M {
            #[allow(unsafe_code)]
            unsafe {
                M(_mm256_andnot_pd(o.0, self.0), _mm256_andnot_pd(o.1, self.1))
            }
        }
        #[inline(always)]
        fn and(self, o: M) -> M {
            #[allow(unsafe_code)]
            unsafe {
                M(_mm256_and_pd(self.0, o.0), _mm256_and_pd(self.1, o.1))
            }
        }
        #[inline(always)]
        fn or(self, o: M) -> M {
            #[allow(unsafe_code)]
            unsafe {
                M(_mm256_or_pd(self.0, o.0), _mm256_or_pd(self.1, o.1))
            }
        }
        /// Bit k set where lane k is true.
        #[inline(always)]
        fn bits(self) -> i32 {
            #[allow(unsafe_code)]
            unsafe {
                _mm256_movemask_pd(self.0) | (_mm256_movemask_pd(self.1) << 4)
            }
        }
    }

    /// `a` where `m`, else `b`.
    #[inline(always)]
    fn sel(m: M, a: F, b: F) -> F {
        #[allow(unsafe_code)]
        unsafe {
            F(_mm256_blendv_pd(b.0, a.0, m.0), _mm256_blendv_pd(b.1, a.1, m.1))
        }
    }

    /// Four consecutive `f64` from field offset `o` of each of four records, transposed: lane j of
    /// the i-th result is field `o + i` of record j.
    #[inline(always)]
    fn transpose4(_: Avx2, k: &[&Kin], o: usize) -> [__m256d; 4] {
        debug_assert!(k.len() == 4 && o + 4 <= size_of::<Kin>() / 8);
        #[allow(unsafe_code)]
        unsafe {
            let p = |j: usize| (k[j] as *const Kin as *const f64).add(o);
            let (r0, r1, r2, r3) = (
                _mm256_loadu_pd(p(0)),
                _mm256_loadu_pd(p(1)),
                _mm256_loadu_pd(p(2)),
                _mm256_loadu_pd(p(3)),
            );
            let (lo01, hi01) = (_mm256_unpacklo_pd(r0, r1), _mm256_unpackhi_pd(r0, r1));
            let (lo23, hi23) = (_mm256_unpacklo_pd(r2, r3), _mm256_unpackhi_pd(r2, r3));
            [
                _mm256_permute2f128_pd::<0x20>(lo01, lo23),
                _mm256_permute2f128_pd::<0x20>(hi01, hi23),
                _mm256_permute2f128_pd::<0x31>(lo01, lo23),
                _mm256_permute2f128_pd::<0x31>(hi01, hi23),
            ]
        }
    }

    /// Fields 8 and 9 (wy, wz) of each of four records, transposed.
    #[inline(always)]
    fn last2(_: Avx2, k: &[&Kin]) -> [__m256d; 2] {
        debug_assert!(k.len() == 4);
        #[allow(unsafe_code)]
        unsafe {
            let p = |j: usize| (k[j] as *const Kin as *const f64).add(8);
            let lo = |j: usize| _mm256_castpd128_pd256(_mm_loadu_pd(p(j)));
            let q02 = _mm256_insertf128_pd::<1>(lo(0), _mm_loadu_pd(p(2)));
            let q13 = _mm256_insertf128_pd::<1>(lo(1), _mm_loadu_pd(p(3)));
            [_mm256_unpacklo_pd(q02, q13), _mm256_unpackhi_pd(q02, q13)]
        }
    }

    /// The ten fields of eight packed records in lanes: x, y, z, r, vx, vy, vz, wx, wy, wz.
    #[inline(always)]
    fn gather(t: Avx2, k: [&Kin; L]) -> [F; 10] {
        let (lo, hi) = (&k[..4], &k[4..]);
        let ([x0, y0, z0, r0], [x1, y1, z1, r1]) = (transpose4(t, lo, 0), transpose4(t, hi, 0));
        let ([vx0, vy0, vz0, wx0], [vx1, vy1, vz1, wx1]) =
            (transpose4(t, lo, 4), transpose4(t, hi, 4));
        let ([wy0, wz0], [wy1, wz1]) = (last2(t, lo), last2(t, hi));
        [
            F(x0, x1),
            F(y0, y1),
            F(z0, z1),
            F(r0, r1),
            F(vx0, vx1),
            F(vy0, vy1),
            F(vz0, vz1),
            F(wx0, wx1),
            F(wy0, wy1),
            F(wz0, wz1),
        ]
    }

    /// [`forces::min_image_1`] in lanes.
    #[inline(always)]
    fn min_image(t: Avx2, d: F, half: f64, len: f64) -> F {
        let (h, l) = (F::splat(t, half), F::splat(t, len));
        sel(d.gt(h), d - l, sel(d.lt(-h), d + l, d))
    }

    /// `forces::onset_weights(delta, vn, dt)` in lanes: (φ, δ_eff).
    #[inline(always)]
    fn onset_weights(t: Avx2, delta: F, vn: F, dt: f64, outside: M) -> (F, F) {
        let c = |x| F::splat(t, x);
        let b = c(0.5) * vn.abs() * c(dt);
        let full = delta.ge(b);
        let none = delta.le(-b);
        // The divisions only where a pair in contact needs them (rare: |δ| < |v_n|Δt/2).
        if full.or(none).or(outside).all() {
            return (sel(full, c(1.0), c(0.0)), sel(full, delta, c(0.0)));
        }
        let s = delta + b;
        let phi = sel(full, c(1.0), sel(none, c(0.0), s / (c(2.0) * b)));
        let eff = sel(full, delta, sel(none, c(0.0), s * s / (c(4.0) * b)));
        (phi, eff)
    }

    /// One batch: `L` pairs `(a, b)` with their tangential springs `xi`; returns the `L` pair
    /// forces (and updates `xi`) exactly as `L` calls of [`forces::ball_pair_kin`] would.
    #[inline(always)]
    fn batch(t: Avx2, kn: &Kernel, pairs: &[[u32; 2]], xi: &mut [Vec3]) -> [PairForce; L] {
        let (l, kin, half, len, dt_hist, num) =
            (kn.law, kn.kin, &kn.half, &kn.len, kn.dt_hist, kn.num);
        let c = |x| F::splat(t, x);
        let [ax, ay, az, ar, avx, avy, avz, awx, awy, awz] =
            gather(t, std::array::from_fn(|k| &kin[pairs[k][0] as usize]));
        let [bx, by, bz, br, bvx, bvy, bvz, bwx, bwy, bwz] =
            gather(t, std::array::from_fn(|k| &kin[pairs[k][1] as usize]));
        let dx = min_image(t, bx - ax, half[0], len[0]);
        let dy = min_image(t, by - ay, half[1], len[1]);
        let dz = min_image(t, bz - az, half[2], len[2]);
        let rs = ar + br;
        let r2 = dx * dx + dy * dy + dz * dz;
        let outside = r2.ge(rs * rs);
        let (dvx, dvy, dvz) = (bvx - avx, bvy - avy, bvz - avz);

        // In contact.
        let dist = r2.sqrt();
        let inv = c(1.0) / dist;
        let (nx, ny, nz) = (dx * inv, dy * inv, dz * inv);
        let delta = rs - dist;
        let h = c(0.5) * delta;
        let (la, lb) = (ar - h, br - h);
        let (ux, uy, uz) = (bwx * lb + awx * la, bwy * lb + awy * la, bwz * lb + awz * la);
        let vrx = dvx - (uy * nz - uz * ny);
        let vry = dvy - (uz * nx - ux * nz);
        let vrz = dvz - (ux * ny - uy * nx);
        let vn = vrx * nx + vry * ny + vrz * nz;
        let (phi, delta_eff) = if num.dt_band > 0.0 {
            onset_weights(t, delta, vn, num.dt_band, outside)
        } else {
            (c(1.0), delta)
        };
        let fn_mag = c(l.k_n) * delta_eff - c(l.c_n) * vn * phi;
        let (vtx, vty, vtz) = (vrx - nx * vn, vry - ny * vn, vrz - nz * vn);
        let (ox, oy, oz) =
            (F::from_fn(t, |k| xi[k].x), F::from_fn(t, |k| xi[k].y), F::from_fn(t, |k| xi[k].z));
        let x_old2 = ox * ox + oy * oy + oz * oz;
        let xn = ox * nx + oy * ny + oz * nz;
        let (mut x0, mut x1, mut x2) = (ox - nx * xn, oy - ny * xn, oz - nz * xn);
        let x_new2 = x0 * x0 + x1 * x1 + x2 * x2;
        let zero = c(0.0);
        let rescale = x_old2.gt(zero).and(x_new2.gt(zero));
        let s = (x_old2 / x_new2).sqrt();
        x0 = sel(rescale, x0 * s, x0);
        x1 = sel(rescale, x1 * s, x1);
        x2 = sel(rescale, x2 * s, x2);
        let dt = c(dt_hist);
        x0 = x0 + vtx * dt;
        x1 = x1 + vty * dt;
        x2 = x2 + vtz * dt;
        let limit = c(l.mu) * fn_mag.abs();
        let (k_t, c_t) = (c(l.k_t), c(l.c_t));
        let (ftx, fty, ftz);
        if num.spring_only {
            let (sx, sy, sz) = (-x0 * k_t, -x1 * k_t, -x2 * k_t);
            let fs2 = sx * sx + sy * sy + sz * sz;
            let slide = fs2.gt(limit * limit);
            let sc = limit / fs2.sqrt();
            ftx = sel(slide, sx * sc, sx - vtx * c_t);
            fty = sel(slide, sy * sc, sy - vty * c_t);
            ftz = sel(slide, sz * sc, sz - vtz * c_t);
            x0 = sel(slide, x0 * sc, x0);
            x1 = sel(slide, x1 * sc, x1);
            x2 = sel(slide, x2 * sc, x2);
        } else {
            let (sx, sy, sz) =
                (-x0 * k_t - vtx * c_t, -x1 * k_t - vty * c_t, -x2 * k_t - vtz * c_t);
            let ft2 = sx * sx + sy * sy + sz * sz;
            let slide = ft2.gt(limit * limit);
            let sc = limit / ft2.sqrt();
            let (mx, my, mz) = (sx * sc, sy * sc, sz * sc);
            (ftx, fty, ftz) = (sel(slide, mx, sx), sel(slide, my, sy), sel(slide, mz, sz));
            if slide.but_not(outside).none() {
                // No pair in contact slides: the springs stay (and the divisions are skipped).
            } else if l.k_t > 0.0 {
                x0 = sel(slide, -(mx + vtx * c_t) / k_t, x0);
                x1 = sel(slide, -(my + vty * c_t) / k_t, x1);
                x2 = sel(slide, -(mz + vtz * c_t) / k_t, x2);
            } else {
                x0 = sel(slide, zero, x0);
                x1 = sel(slide, zero, x1);
                x2 = sel(slide, zero, x2);
            }
        }
        let (fx, fy, fz) = (nx * fn_mag + ftx, ny * fn_mag + fty, nz * fn_mag + ftz);
        let (cx, cy, cz) = (ny * fz - nz * fy, nz * fx - nx * fz, nx * fy - ny * fx);

        // Out-of-contact lanes get no force and no spring, without a branch per lane.
        let o = |v: F| sel(outside, zero, v).lanes();
        let (x0, x1, x2) = (o(x0), o(x1), o(x2));
        let (fx, fy, fz) = (o(fx), o(fy), o(fz));
        let (tax, tay, taz) = (o(-cx * la), o(-cy * la), o(-cz * la));
        let (tbx, tby, tbz) = (o(-cx * lb), o(-cy * lb), o(-cz * lb));
        let mut out: [PairForce; L] = std::array::from_fn(|k| {
            xi[k] = Vec3::new(x0[k], x1[k], x2[k]);
            PairForce {
                f: Vec3::new(fx[k], fy[k], fz[k]),
                ta: Vec3::new(tax[k], tay[k], taz[k]),
                tb: Vec3::new(tbx[k], tby[k], tbz[k]),
            }
        });
        // The release band of a pair just outside contact may apply: the scalar kernel decides
        // (as rarely as the scalar kernel itself takes that branch).
        if num.dt_band > 0.0 {
            let x2b = (dvx * dvx + dvy * dvy + dvz * dvz) * c(num.dt_band) * c(num.dt_band);
            let rest = (r2 - rs * rs) - c(0.25) * x2b;
            let band = outside.and(rest.le(zero).or((rest * rest).le(rs * rs * x2b))).bits();
            if band != 0 {
                for k in 0..L {
                    if band & (1 << k) != 0 {
                        let (a, b) = (pairs[k][0] as usize, pairs[k][1] as usize);
                        out[k] = forces::ball_pair_kin(
                            l, &kin[a], &kin[b], half, len, &mut xi[k], dt_hist, num,
                        );
                    }
                }
            }
        }
        out
    }

    /// Batches of `L`, then the remainder through the scalar kernel, in pair order.
    #[target_feature(enable = "avx2")]
    pub(super) fn pairs_avx2(
        t: Avx2,
        kn: &Kernel,
        pairs: &[[u32; 2]],
        xi: &mut [Vec3],
        out: &mut Sink,
    ) {
        let n_full = pairs.len() / L * L;
        for (c, (prs, xs)) in
            pairs[..n_full].chunks_exact(L).zip(xi[..n_full].chunks_exact_mut(L)).enumerate()
        {
            let pf = batch(t, kn, prs, xs);
            for (k, f) in pf.iter().enumerate() {
                out.put(prs[k], c * L + k, f);
            }
        }
        let (prs, xs) = (&pairs[n_full..], &mut xi[n_full..]);
        super::pairs_scalar(kn, n_full, prs, xs, out);
    }
}

/// The linear-law forces of `pairs` (with springs `xi`), handed to `out` in pair order: eight
/// at a time on AVX2 where this CPU has it, else one at a time; the same bits either way.
pub(crate) fn linear_pairs(kn: &Kernel, pairs: &[[u32; 2]], xi: &mut [Vec3], out: &mut Sink) {
    debug_assert_eq!(pairs.len(), xi.len());
    #[cfg(target_arch = "x86_64")]
    if let Some(t) = avx::Avx2::detect() {
        // SAFETY: `t` proves the CPU has AVX2, the only requirement of `pairs_avx2`.
        #[allow(unsafe_code)]
        unsafe {
            avx::pairs_avx2(t, kn, pairs, xi, out);
        }
        return;
    }
    pairs_scalar(kn, 0, pairs, xi, out);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A reproducible stream of numbers in [0, 1).
    fn rng(state: &mut u64) -> f64 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn lanes_match_the_scalar_kernel_bit_for_bit() {
        #[cfg(target_arch = "x86_64")]
        if avx::Avx2::detect().is_none() {
            eprintln!("this CPU has no AVX2: both sides of the test run the scalar kernel");
        }
        let mut st = 0x9e37_79b9_7f4a_7c15u64;
        let n = 64;
        let kin: Vec<Kin> = (0..n)
            .map(|_| {
                let mut q = Kin::default();
                for c in 0..3 {
                    q.x[c] = 0.02 * rng(&mut st);
                    q.v[c] = 0.2 * (rng(&mut st) - 0.5);
                    q.w[c] = 20.0 * (rng(&mut st) - 0.5);
                }
                q.r = 0.004 + 0.004 * rng(&mut st);
                q
            })
            .collect();
        let pairs: Vec<[u32; 2]> =
            (0..n as u32).flat_map(|a| (a + 1..n as u32).map(move |b| [a, b])).collect();
        let xi0: Vec<Vec3> = (0..pairs.len())
            .map(|k| {
                if k % 3 == 0 {
                    Vec3::zeros()
                } else {
                    1e-5 * Vec3::new(rng(&mut st) - 0.5, rng(&mut st) - 0.5, rng(&mut st) - 0.5)
                }
            })
            .collect();
        let (half, len) = ([0.01, f64::INFINITY, 0.01], [0.02, f64::INFINITY, 0.02]);
        for (mu, spring_only, dt_band) in
            [(0.5, false, 1e-3), (0.001, true, 1e-3), (0.3, false, 0.0)]
        {
            let l = Linear { k_n: 1e4, k_t: 2e3, c_n: 0.5, c_t: 0.1, mu };
            let num = Numerics { dt_band, spring_only };
            let mut xs = xi0.clone();
            let mut want = Vec::new();
            for (k, pr) in pairs.iter().enumerate() {
                let (a, b) = (pr[0] as usize, pr[1] as usize);
                let pf =
                    forces::ball_pair_kin(&l, &kin[a], &kin[b], &half, &len, &mut xs[k], 1e-5, num);
                want.push(pf);
            }
            let mut xl = xi0.clone();
            let mut got = vec![PairForce::default(); pairs.len()];
            let mut sink = Sink { acc: None, store: Some(&mut got), base: 0, end: u32::MAX };
            let kn = Kernel { law: &l, kin: &kin, half, len, dt_hist: 1e-5, num };
            linear_pairs(&kn, &pairs, &mut xl, &mut sink);
            let bits = |v: &Vec3| [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()];
            let (mut touching, mut released) = (0, 0);
            for k in 0..pairs.len() {
                touching += usize::from(want[k].f.x != 0.0);
                // The release band: a force with no torques (see `ball_pair_kin`).
                released += usize::from(want[k].f.x != 0.0 && want[k].ta == Vec3::zeros());
                assert_eq!(bits(&xs[k]), bits(&xl[k]), "spring of pair {k}");
                assert_eq!(bits(&want[k].f), bits(&got[k].f), "force of pair {k}");
                assert_eq!(bits(&want[k].ta), bits(&got[k].ta), "torque a of pair {k}");
                assert_eq!(bits(&want[k].tb), bits(&got[k].tb), "torque b of pair {k}");
            }
            assert!(touching > 20, "only {touching} pairs touch: the test does not cover contacts");
            assert!(dt_band == 0.0 || released > 0, "no pair in the release band");
            eprintln!("{touching} pairs touch, {released} in the release band");
        }
    }
}
