//! Direct constant-coefficient Poisson solver ∇²p = f on the cell centres (CaNS approach):
//! real FFT (half-complex) along periodic x/z, DCT-II/III along wall x/z, and a tridiagonal
//! (Thomas) solve along y for walls (or a real FFT if y is periodic). O(N log N), no
//! allocation per solve, rayon-parallel over planes with results independent of thread count.
//!
//! Discrete operator: the 7-point Laplacian (p_{i+1} − 2p_i + p_{i−1})/Δ² per axis, with
//! periodic wrap or zero-gradient (ghost = interior) at walls — exactly the divergence of the
//! MAC gradient with zero normal velocity on walls. The constant mode is singular; the solver
//! returns the solution whose last y entry of the mean mode is 0 (pressure is defined up to a
//! constant). Work layouts: B = [j][k][i] (x–z planes per y index, where the x and z transforms
//! run) and A = [k][j][i] (x–y planes per z index, where the y solve runs); i fastest.

use std::sync::Arc;

use rayon::prelude::*;
use rustdct::{DctPlanner, TransformType2And3};
use rustfft::{Fft, FftPlanner, num_complex::Complex};

use crate::grid::{Axis, Boundaries, Grid};

/// Number of scratch groups: planes are dealt to this many work units (deterministic
/// results do not depend on it: every line transform is independent).
const GROUPS: usize = 16;

enum LineKind {
    Periodic { fwd: Arc<dyn Fft<f64>>, inv: Arc<dyn Fft<f64>> },
    Neumann { dct: Arc<dyn TransformType2And3<f64>> },
}

/// A real-to-real transform of length n that diagonalizes the 1-D second difference.
struct LineTransform {
    n: usize,
    kind: LineKind,
    /// Eigenvalues of the second difference times Δ² (≤ 0), per transformed index.
    sigma: Vec<f64>,
    /// inverse(forward(x)) = norm · x.
    norm: f64,
}

impl LineTransform {
    fn new(
        n: usize,
        periodic: bool,
        ffts: &mut FftPlanner<f64>,
        dcts: &mut DctPlanner<f64>,
    ) -> Self {
        use std::f64::consts::PI;
        if periodic {
            let sigma = (0..n)
                .map(|m| {
                    let k = m.min(n - m) as f64;
                    -4.0 * (PI * k / n as f64).sin().powi(2)
                })
                .collect();
            Self {
                n,
                kind: LineKind::Periodic {
                    fwd: ffts.plan_fft_forward(n),
                    inv: ffts.plan_fft_inverse(n),
                },
                sigma,
                norm: n as f64,
            }
        } else {
            let sigma =
                (0..n).map(|m| -4.0 * (PI * m as f64 / (2.0 * n as f64)).sin().powi(2)).collect();
            Self {
                n,
                kind: LineKind::Neumann { dct: dcts.plan_dct2(n) },
                sigma,
                norm: n as f64 / 2.0,
            }
        }
    }

    fn scratch_len(&self) -> (usize, usize) {
        match &self.kind {
            LineKind::Periodic { fwd, inv } => {
                (fwd.get_inplace_scratch_len().max(inv.get_inplace_scratch_len()), 0)
            }
            LineKind::Neumann { dct } => (0, dct.get_scratch_len()),
        }
    }

    /// Transforms `count` lines of `data` starting at `start(l)` with element stride `stride`.
    fn lines(
        &self,
        data: &mut [f64],
        count: usize,
        start: impl Fn(usize) -> usize,
        stride: usize,
        forward: bool,
        s: &mut LineScratch,
    ) {
        let n = self.n;
        match &self.kind {
            LineKind::Neumann { dct } => {
                let buf = &mut s.real[..n];
                for l in 0..count {
                    let o = start(l);
                    for m in 0..n {
                        buf[m] = data[o + m * stride];
                    }
                    if forward {
                        dct.process_dct2_with_scratch(buf, &mut s.dct_scratch);
                    } else {
                        dct.process_dct3_with_scratch(buf, &mut s.dct_scratch);
                    }
                    for m in 0..n {
                        data[o + m * stride] = buf[m];
                    }
                }
            }
            LineKind::Periodic { fwd, inv } => {
                let z = &mut s.cplx[..n];
                let mut l = 0;
                while l < count {
                    let oa = start(l);
                    let ob = if l + 1 < count { Some(start(l + 1)) } else { None };
                    if forward {
                        for m in 0..n {
                            let im = ob.map_or(0.0, |ob| data[ob + m * stride]);
                            z[m] = Complex::new(data[oa + m * stride], im);
                        }
                        fwd.process_with_scratch(z, &mut s.fft_scratch);
                        unpack_pair(z, data, oa, ob, stride);
                    } else {
                        pack_pair(z, data, oa, ob, stride);
                        inv.process_with_scratch(z, &mut s.fft_scratch);
                        for m in 0..n {
                            data[oa + m * stride] = z[m].re;
                            if let Some(ob) = ob {
                                data[ob + m * stride] = z[m].im;
                            }
                        }
                    }
                    l += 2;
                }
            }
        }
    }
}

/// Splits the FFT of x + iy (x, y real) into the half-complex spectra of x and y:
/// hc[0] = Re X₀, hc[k] = Re X_k and hc[n−k] = Im X_k for 0 < k < n/2, hc[n/2] = Re X_{n/2}.
fn unpack_pair(z: &[Complex<f64>], data: &mut [f64], oa: usize, ob: Option<usize>, st: usize) {
    let n = z.len();
    data[oa] = z[0].re;
    if let Some(ob) = ob {
        data[ob] = z[0].im;
    }
    for k in 1..n.div_ceil(2) {
        let zk = z[k];
        let zc = z[n - k].conj();
        let x = (zk + zc) * 0.5;
        let d = (zk - zc) * 0.5; // = i·Y
        data[oa + k * st] = x.re;
        data[oa + (n - k) * st] = x.im;
        if let Some(ob) = ob {
            data[ob + k * st] = d.im;
            data[ob + (n - k) * st] = -d.re;
        }
    }
    if n.is_multiple_of(2) {
        data[oa + (n / 2) * st] = z[n / 2].re;
        if let Some(ob) = ob {
            data[ob + (n / 2) * st] = z[n / 2].im;
        }
    }
}

/// Inverse of [`unpack_pair`]: rebuilds Z = X + iY from two half-complex spectra.
fn pack_pair(z: &mut [Complex<f64>], data: &[f64], oa: usize, ob: Option<usize>, st: usize) {
    let n = z.len();
    let b = |m: usize| ob.map_or(0.0, |ob| data[ob + m * st]);
    z[0] = Complex::new(data[oa], b(0));
    for k in 1..n.div_ceil(2) {
        let (xr, xi) = (data[oa + k * st], data[oa + (n - k) * st]);
        let (yr, yi) = (b(k), b(n - k));
        z[k] = Complex::new(xr - yi, xi + yr);
        z[n - k] = Complex::new(xr + yi, -xi + yr);
    }
    if n.is_multiple_of(2) {
        z[n / 2] = Complex::new(data[oa + (n / 2) * st], b(n / 2));
    }
}

/// Per-group scratch, allocated once.
struct LineScratch {
    cplx: Vec<Complex<f64>>,
    fft_scratch: Vec<Complex<f64>>,
    real: Vec<f64>,
    dct_scratch: Vec<f64>,
    /// Thomas c' coefficients for one x–y plane.
    cprime: Vec<f64>,
}

/// The direct solver; owns its work arrays.
pub struct PoissonSolver {
    n: [usize; 3],
    dx2: f64,
    tx: LineTransform,
    tz: LineTransform,
    /// Transform along y when y is periodic; `None` = walls, Thomas solve.
    ty: Option<LineTransform>,
    /// Work array in B layout [j][k][i] (input and output of [`Self::solve`]).
    b: Vec<f64>,
    /// Work array in A layout [k][j][i].
    a: Vec<f64>,
    scratch: Vec<LineScratch>,
}

impl PoissonSolver {
    /// Plans the transforms and allocates the work arrays for `grid` and `bounds`.
    pub fn new(grid: &Grid, bounds: &Boundaries) -> Self {
        let mut ffts = FftPlanner::new();
        let mut dcts = DctPlanner::new();
        let n = grid.n;
        let tx = LineTransform::new(n[0], bounds.is_periodic(Axis::X), &mut ffts, &mut dcts);
        let tz = LineTransform::new(n[2], bounds.is_periodic(Axis::Z), &mut ffts, &mut dcts);
        let ty = bounds
            .is_periodic(Axis::Y)
            .then(|| LineTransform::new(n[1], true, &mut ffts, &mut dcts));
        let nmax = n[0].max(n[1]).max(n[2]);
        let mut fs = 0;
        let mut ds = 0;
        for t in [Some(&tx), Some(&tz), ty.as_ref()].into_iter().flatten() {
            let (f, d) = t.scratch_len();
            fs = fs.max(f);
            ds = ds.max(d);
        }
        let scratch = (0..GROUPS)
            .map(|_| LineScratch {
                cplx: vec![Complex::new(0.0, 0.0); nmax],
                fft_scratch: vec![Complex::new(0.0, 0.0); fs],
                real: vec![0.0; nmax],
                dct_scratch: vec![0.0; ds],
                cprime: vec![0.0; n[0] * n[1]],
            })
            .collect();
        let cells = n[0] * n[1] * n[2];
        Self {
            n,
            dx2: grid.dx_m * grid.dx_m,
            tx,
            tz,
            ty,
            b: vec![0.0; cells],
            a: vec![0.0; cells],
            scratch,
        }
    }

    /// The B-layout work array [j][k][i]: write f here before [`Self::solve`], read p after.
    pub fn rhs_mut(&mut self) -> &mut [f64] {
        &mut self.b
    }
    /// The solution in B layout [j][k][i] after [`Self::solve`].
    pub fn solution(&self) -> &[f64] {
        &self.b
    }
    /// Flat index in B layout of cell (i, j, k).
    pub fn b_index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.n[0] * (k + self.n[2] * j)
    }

    /// Solves ∇²p = f in place in the B array.
    pub fn solve(&mut self) {
        let [nx, ny, nz] = self.n;
        let plane_b = nx * nz;
        let plane_a = nx * ny;
        let scale =
            self.dx2 / (self.tx.norm * self.tz.norm * self.ty.as_ref().map_or(1.0, |t| t.norm));
        let (tx, tz, ty) = (&self.tx, &self.tz, &self.ty);
        let per_b = ny.div_ceil(GROUPS);
        let per_a = nz.div_ceil(GROUPS);

        // 1. Forward x and z transforms on every x–z plane (B layout).
        self.b.par_chunks_mut(per_b * plane_b).zip(self.scratch.par_iter_mut()).for_each(
            |(chunk, s)| {
                for plane in chunk.chunks_mut(plane_b) {
                    tx.lines(plane, nz, |r| r * nx, 1, true, s);
                    tz.lines(plane, nx, |c| c, nx, true, s);
                }
            },
        );

        // 2. Transpose B → A and solve along y for every (kx, kz) mode.
        let b = &self.b;
        let sx = &tx.sigma;
        let sz = &tz.sigma;
        self.a
            .par_chunks_mut(per_a * plane_a)
            .zip(self.scratch.par_iter_mut())
            .enumerate()
            .for_each(|(g, (chunk, s))| {
                for (kk, plane) in chunk.chunks_mut(plane_a).enumerate() {
                    let k = g * per_a + kk;
                    for j in 0..ny {
                        let src = &b[(j * nz + k) * nx..][..nx];
                        plane[j * nx..][..nx].copy_from_slice(src);
                    }
                    match ty {
                        None => thomas_plane(plane, &mut s.cprime, nx, ny, sx, sz[k], scale),
                        Some(t) => {
                            t.lines(plane, nx, |c| c, nx, true, s);
                            for j in 0..ny {
                                let sy = t.sigma[j] + sz[k];
                                for (i, v) in plane[j * nx..][..nx].iter_mut().enumerate() {
                                    let lam = sx[i] + sy;
                                    *v = if lam.abs() < 1e-14 { 0.0 } else { *v * scale / lam };
                                }
                            }
                            t.lines(plane, nx, |c| c, nx, false, s);
                        }
                    }
                }
            });

        // 3. Transpose A → B and inverse z and x transforms.
        let a = &self.a;
        self.b
            .par_chunks_mut(per_b * plane_b)
            .zip(self.scratch.par_iter_mut())
            .enumerate()
            .for_each(|(g, (chunk, s))| {
                for (jj, plane) in chunk.chunks_mut(plane_b).enumerate() {
                    let j = g * per_b + jj;
                    for k in 0..nz {
                        plane[k * nx..][..nx].copy_from_slice(&a[(k * ny + j) * nx..][..nx]);
                    }
                    tz.lines(plane, nx, |c| c, nx, false, s);
                    tx.lines(plane, nz, |r| r * nx, 1, false, s);
                }
            });
    }
}

/// Thomas solve along y (rows of the x–y plane) for all x modes at once, zero-gradient ends:
/// (p_{j−1} − 2p_j + p_{j+1}) + (σx + σz) p_j = scale·f_j. A singular (mean) mode gets 0 in the
/// last row.
fn thomas_plane(
    d: &mut [f64],
    cp: &mut [f64],
    nx: usize,
    ny: usize,
    sx: &[f64],
    szk: f64,
    scale: f64,
) {
    for j in 0..ny {
        let ends = if j == 0 { 1.0 } else { 0.0 } + if j == ny - 1 { 1.0 } else { 0.0 };
        let base = -2.0 + ends + szk;
        let (before, rest) = d.split_at_mut(j * nx);
        let row = &mut rest[..nx];
        let (cbefore, crest) = cp.split_at_mut(j * nx);
        let crow = &mut crest[..nx];
        if j == 0 {
            for i in 0..nx {
                let inv = 1.0 / (base + sx[i]);
                crow[i] = inv;
                row[i] *= scale * inv;
            }
        } else {
            let prow = &before[(j - 1) * nx..];
            let cprev = &cbefore[(j - 1) * nx..];
            for i in 0..nx {
                let den = base + sx[i] - cprev[i];
                let inv = if den.abs() < 1e-12 { 0.0 } else { 1.0 / den };
                crow[i] = inv;
                row[i] = (row[i] * scale - prow[i]) * inv;
            }
        }
    }
    for j in (0..ny - 1).rev() {
        let (lo, hi) = d.split_at_mut((j + 1) * nx);
        let row = &mut lo[j * nx..];
        let next = &hi[..nx];
        let crow = &cp[j * nx..][..nx];
        for i in 0..nx {
            row[i] -= crow[i] * next[i];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{bc, grid::BoundaryKind, ops};

    fn pseudo(i: usize) -> f64 {
        let x = (i as u64).wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((x >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    }

    fn check(n: [usize; 3], b: Boundaries) {
        let g = Grid::new(n, 0.1, [0.0; 3]).expect("valid grid");
        let rho = vec![1.0; g.len()];
        let mut beta = crate::state::FaceField::zeros(&g);
        ops::face_beta(&g, &rho, &mut beta);
        let mut p = (0..g.len()).map(pseudo).collect::<Vec<_>>();
        bc::fill_scalar(&g, &b, &mut p);
        let mut f = vec![0.0; g.len()];
        ops::div_beta_grad(&g, &beta, &p, 0.0, &mut f);
        let mut solver = PoissonSolver::new(&g, &b);
        ops::padded_to_b(&g, &f, 1.0, solver.rhs_mut());
        solver.solve();
        let mut q = vec![0.0; g.len()];
        ops::b_to_padded(&g, solver.solution(), 1.0, &mut q);
        bc::fill_scalar(&g, &b, &mut q);
        let mut f2 = vec![0.0; g.len()];
        ops::div_beta_grad(&g, &beta, &q, 0.0, &mut f2);
        let fmax = f.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        let err = f.iter().zip(&f2).fold(0.0_f64, |a, (x, y)| a.max((x - y).abs()));
        assert!(err < 1e-11 * fmax, "{n:?} {b:?}: residual {err:e} vs {fmax:e}");
    }

    #[test]
    fn direct_solver_inverts_the_discrete_laplacian() {
        use BoundaryKind::*;
        check([8, 6, 10], Boundaries::periodic());
        check([7, 5, 9], Boundaries::periodic());
        check([8, 6, 10], Boundaries::sheet_flow());
        check([9, 7, 5], Boundaries::closed_box());
        check(
            [6, 8, 7],
            Boundaries { low: [NoSlip, Periodic, FreeSlip], high: [NoSlip, Periodic, NoSlip] },
        );
    }
}
