//! Direct constant-coefficient Poisson/Helmholtz solver (∇² − λ)x = f (CaNS approach): real
//! FFT (half-complex) along periodic x/z, real trigonometric transforms along wall x/z (DCT-II
//! for zero-gradient, DST-II for anti-mirrored ghosts, DST-IV/DCT-IV for mixed ends, DST-I for
//! the wall-normal velocity on its faces), and a tridiagonal (Thomas) solve along y for walls
//! (or a real FFT if y is periodic). O(N log N), no allocation per solve, rayon-parallel over
//! planes with results independent of thread count. The pressure uses zero-gradient walls;
//! the Crank–Nicolson viscous step uses the ghost rules of each velocity component.
//!
//! Discrete operator: the 7-point Laplacian (p_{i+1} − 2p_i + p_{i−1})/Δ² per axis, with
//! periodic wrap or zero-gradient (ghost = interior) at walls — exactly the divergence of the
//! MAC gradient with zero normal velocity on walls. The constant mode is singular; the solver
//! returns the solution whose last y entry of the mean mode is 0 (pressure is defined up to a
//! constant). Work layouts: B = `[j][k][i]` (x–z planes per y index, where the x and z transforms
//! run) and A = `[k][j][i]` (x–y planes per z index, where the y solve runs); i fastest.

use std::sync::Arc;

use rayon::prelude::*;
use rustdct::{DctPlanner, TransformType2And3};
use rustfft::{Fft, FftPlanner, num_complex::Complex};

use crate::grid::{Axis, Boundaries, Grid};

/// Number of scratch groups: planes are dealt to this many work units (deterministic
/// results do not depend on it: every line transform is independent).
const GROUPS: usize = 16;

/// Boundary behaviour of a field along one axis (what its ghost rule implies).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AxisKind {
    /// Periodic.
    Periodic,
    /// Cell-centred, ghost = +interior at both ends (pressure; free-slip tangential velocity).
    Neumann,
    /// Cell-centred, ghost = −interior at both ends (no-slip tangential velocity).
    Dirichlet,
    /// Cell-centred, ghost −interior at the low end, +interior at the high end.
    DirichletNeumann,
    /// Cell-centred, ghost +interior at the low end, −interior at the high end.
    NeumannDirichlet,
    /// Face-located wall-normal velocity: entry 0 is the low wall (held 0), entries 1..n are
    /// unknowns, the high wall (entry n) is 0.
    FaceDirichlet,
}

impl AxisKind {
    /// The kind of velocity component `comp` along `axis` for boundaries `b`.
    pub fn of_velocity(b: &Boundaries, comp: usize, axis: usize) -> Self {
        use crate::grid::BoundaryKind::*;
        match (b.low[axis], b.high[axis]) {
            (Periodic, _) => AxisKind::Periodic,
            _ if comp == axis => AxisKind::FaceDirichlet,
            (NoSlip, NoSlip) => AxisKind::Dirichlet,
            (NoSlip, _) => AxisKind::DirichletNeumann,
            (_, NoSlip) => AxisKind::NeumannDirichlet,
            _ => AxisKind::Neumann,
        }
    }
    /// The kind of a cell-centred scalar with zero-gradient walls (pressure).
    pub fn of_pressure(b: &Boundaries, axis: usize) -> Self {
        if b.is_periodic(Axis::ALL[axis]) { AxisKind::Periodic } else { AxisKind::Neumann }
    }
}

enum LineKind {
    Periodic {
        fwd: Arc<dyn Fft<f64>>,
        inv: Arc<dyn Fft<f64>>,
    },
    Dct2 {
        t: Arc<dyn TransformType2And3<f64>>,
    },
    /// DCT-II / DCT-III of two real lines at once through one complex FFT of the same length
    /// (Makhoul's even–odd reordering; even n). `tw[k]` = e^{−iπk/(2n)}.
    Dct2Pairs {
        fwd: Arc<dyn Fft<f64>>,
        inv: Arc<dyn Fft<f64>>,
        tw: Vec<Complex<f64>>,
    },
    Dst2 {
        t: Arc<dyn TransformType2And3<f64>>,
    },
    Dct4 {
        t: Arc<dyn rustdct::TransformType4<f64>>,
    },
    Dst4 {
        t: Arc<dyn rustdct::TransformType4<f64>>,
    },
    /// On entries 1..n (length n − 1); entry 0 stays 0.
    Dst1 {
        t: Arc<dyn rustdct::Dst1<f64>>,
    },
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
        kind: AxisKind,
        ffts: &mut FftPlanner<f64>,
        dcts: &mut DctPlanner<f64>,
    ) -> Self {
        use std::f64::consts::PI;
        let nf = n as f64;
        let sin2 = |x: f64| -4.0 * x.sin().powi(2);
        let (kind, sigma, norm): (LineKind, Vec<f64>, f64) = match kind {
            AxisKind::Periodic => (
                LineKind::Periodic { fwd: ffts.plan_fft_forward(n), inv: ffts.plan_fft_inverse(n) },
                (0..n).map(|m| sin2(PI * m.min(n - m) as f64 / nf)).collect(),
                nf,
            ),
            AxisKind::Neumann if n >= 4 && n.is_multiple_of(2) => (
                LineKind::Dct2Pairs {
                    fwd: ffts.plan_fft_forward(n),
                    inv: ffts.plan_fft_inverse(n),
                    tw: (0..n)
                        .map(|k| Complex::from_polar(1.0, -PI * k as f64 / (2.0 * nf)))
                        .collect(),
                },
                (0..n).map(|m| sin2(PI * m as f64 / (2.0 * nf))).collect(),
                nf / 2.0,
            ),
            AxisKind::Neumann => (
                LineKind::Dct2 { t: dcts.plan_dct2(n) },
                (0..n).map(|m| sin2(PI * m as f64 / (2.0 * nf))).collect(),
                nf / 2.0,
            ),
            AxisKind::Dirichlet => (
                LineKind::Dst2 { t: dcts.plan_dst2(n) },
                (0..n).map(|m| sin2(PI * (m + 1) as f64 / (2.0 * nf))).collect(),
                nf / 2.0,
            ),
            AxisKind::DirichletNeumann => (
                LineKind::Dst4 { t: dcts.plan_dst4(n) },
                (0..n).map(|m| sin2(PI * (2 * m + 1) as f64 / (4.0 * nf))).collect(),
                nf / 2.0,
            ),
            AxisKind::NeumannDirichlet => (
                LineKind::Dct4 { t: dcts.plan_dct4(n) },
                (0..n).map(|m| sin2(PI * (2 * m + 1) as f64 / (4.0 * nf))).collect(),
                nf / 2.0,
            ),
            AxisKind::FaceDirichlet => (
                LineKind::Dst1 { t: dcts.plan_dst1(n - 1) },
                // Index 0 is the wall entry: give it a non-zero dummy eigenvalue (its value is 0).
                std::iter::once(-1.0)
                    .chain((1..n).map(|m| sin2(PI * m as f64 / (2.0 * nf))))
                    .collect(),
                nf / 2.0,
            ),
        };
        Self { n, kind, sigma, norm }
    }

    fn scratch_len(&self) -> (usize, usize) {
        match &self.kind {
            LineKind::Periodic { fwd, inv } | LineKind::Dct2Pairs { fwd, inv, .. } => {
                (fwd.get_inplace_scratch_len().max(inv.get_inplace_scratch_len()), 0)
            }
            LineKind::Dct2 { t } | LineKind::Dst2 { t } => (0, t.get_scratch_len()),
            LineKind::Dct4 { t } | LineKind::Dst4 { t } => (0, t.get_scratch_len()),
            LineKind::Dst1 { t } => (0, t.get_scratch_len()),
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
            LineKind::Dct2Pairs { fwd, inv, tw } => {
                let z = &mut s.cplx[..n];
                let mut l = 0;
                while l < count {
                    let b = if l + 1 < count { Some(start(l + 1)) } else { None };
                    let pair = LinePair { a: start(l), b, stride };
                    let sc = &mut s.fft_scratch;
                    if forward {
                        dct2_pair(pair, data, z, (tw, fwd.as_ref()), sc);
                    } else {
                        dct3_pair(pair, data, z, (tw, inv.as_ref()), sc);
                    }
                    l += 2;
                }
            }
            real => {
                let first = usize::from(matches!(real, LineKind::Dst1 { .. }));
                let buf = &mut s.real[first..n];
                let sc = &mut s.dct_scratch;
                for l in 0..count {
                    let o = start(l);
                    for m in first..n {
                        buf[m - first] = data[o + m * stride];
                    }
                    match (real, forward) {
                        (LineKind::Dct2 { t }, true) => t.process_dct2_with_scratch(buf, sc),
                        (LineKind::Dct2 { t }, false) => t.process_dct3_with_scratch(buf, sc),
                        (LineKind::Dst2 { t }, true) => t.process_dst2_with_scratch(buf, sc),
                        (LineKind::Dst2 { t }, false) => t.process_dst3_with_scratch(buf, sc),
                        (LineKind::Dct4 { t }, _) => t.process_dct4_with_scratch(buf, sc),
                        (LineKind::Dst4 { t }, _) => t.process_dst4_with_scratch(buf, sc),
                        (LineKind::Dst1 { t }, _) => {
                            // rustdct 0.7's FFT-based DST-I (length ≥ 25) reads its scratch as
                            // zero padding: a reused, dirty scratch corrupts the result.
                            sc.fill(0.0);
                            t.process_dst1_with_scratch(buf, sc)
                        }
                        (LineKind::Periodic { .. } | LineKind::Dct2Pairs { .. }, _) => {}
                    }
                    for m in first..n {
                        data[o + m * stride] = buf[m - first];
                    }
                }
            }
        }
    }
}

/// Two lines of a work array transformed together: the one at `a` and, if any, the one at `b`,
/// both with element stride `stride`.
#[derive(Clone, Copy)]
struct LinePair {
    a: usize,
    b: Option<usize>,
    stride: usize,
}

/// Unnormalised DCT-II, X_k = Σ x_n cos(πk(2n+1)/(2N)) (rustdct's convention), of the line at
/// `lines.a` and of the one at `lines.b`, in place, through one complex FFT of length N (Makhoul
/// 1980): v = (x₀, x₂, …, x₃, x₁) (even entries up, odd entries down), V = FFT(v),
/// X_k = Re(e^{−iπk/(2N)} V_k); the two lines travel as the real and imaginary parts of z.
fn dct2_pair(
    lines: LinePair,
    data: &mut [f64],
    z: &mut [Complex<f64>],
    (tw, fft): (&[Complex<f64>], &dyn Fft<f64>),
    scratch: &mut [Complex<f64>],
) {
    let LinePair { a: oa, b: ob, stride: st } = lines;
    let n = z.len();
    let h = n / 2;
    let at = |o: Option<usize>, m: usize| o.map_or(0.0, |o| data[o + m * st]);
    for m in 0..h {
        z[m] = Complex::new(data[oa + 2 * m * st], at(ob, 2 * m));
        z[n - 1 - m] = Complex::new(data[oa + (2 * m + 1) * st], at(ob, 2 * m + 1));
    }
    fft.process_with_scratch(z, scratch);
    for k in 0..n {
        let zk = z[k];
        let zc = z[(n - k) % n].conj();
        // V_a = (Z_k + conj Z_{N−k})/2, V_b = (Z_k − conj Z_{N−k})/(2i).
        let va = (zk + zc) * 0.5;
        let d = (zk - zc) * 0.5;
        let vb = Complex::new(d.im, -d.re);
        data[oa + k * st] = tw[k].re * va.re - tw[k].im * va.im;
        if let Some(ob) = ob {
            data[ob + k * st] = tw[k].re * vb.re - tw[k].im * vb.im;
        }
    }
}

/// Unnormalised DCT-III, x_n = X₀/2 + Σ_{k≥1} X_k cos(πk(2n+1)/(2N)) (rustdct's convention, so
/// DCT-III(DCT-II(x)) = N/2·x), of the two `lines`, in place, through one inverse
/// complex FFT: V_k = e^{iπk/(2N)}(X_k − i X_{N−k}) (X_N = 0), v = IFFT(V)/2, then the
/// even–odd reordering of [`dct2_pair`] undone.
fn dct3_pair(
    lines: LinePair,
    data: &mut [f64],
    z: &mut [Complex<f64>],
    (tw, ifft): (&[Complex<f64>], &dyn Fft<f64>),
    scratch: &mut [Complex<f64>],
) {
    let LinePair { a: oa, b: ob, stride: st } = lines;
    let n = z.len();
    let h = n / 2;
    let at = |o: Option<usize>, m: usize| o.map_or(0.0, |o| data[o + m * st]);
    for k in 0..n {
        let (xa, xb) = (data[oa + k * st], at(ob, k));
        let (ya, yb) = if k == 0 { (0.0, 0.0) } else { (data[oa + (n - k) * st], at(ob, n - k)) };
        let w = tw[k].conj();
        // V_a = w (X_a,k − i X_a,N−k), V_b likewise; Z = V_a + i V_b.
        let va = w * Complex::new(xa, -ya);
        let vb = w * Complex::new(xb, -yb);
        z[k] = Complex::new(va.re - vb.im, va.im + vb.re);
    }
    ifft.process_with_scratch(z, scratch);
    for m in 0..h {
        let (e, o) = (z[m] * 0.5, z[n - 1 - m] * 0.5);
        data[oa + 2 * m * st] = e.re;
        data[oa + (2 * m + 1) * st] = o.re;
        if let Some(ob) = ob {
            data[ob + 2 * m * st] = e.im;
            data[ob + (2 * m + 1) * st] = o.im;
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
    /// Kind along y (end rules of the Thomas solve).
    ky: AxisKind,
    /// Work array in B layout `[j][k][i]` (input and output of [`Self::solve`]).
    b: Vec<f64>,
    /// Work array in A layout `[k][j][i]`.
    a: Vec<f64>,
    scratch: Vec<LineScratch>,
}

impl PoissonSolver {
    /// The pressure solver (zero-gradient walls) for `grid` and `bounds`.
    pub fn new(grid: &Grid, bounds: &Boundaries) -> Self {
        let k = |a| AxisKind::of_pressure(bounds, a);
        Self::with_kinds(grid, [k(0), k(1), k(2)])
    }

    /// The Helmholtz solver for velocity component `comp` (its ghost rules on each axis).
    pub fn for_velocity(grid: &Grid, bounds: &Boundaries, comp: usize) -> Self {
        let k = |a| AxisKind::of_velocity(bounds, comp, a);
        Self::with_kinds(grid, [k(0), k(1), k(2)])
    }

    /// Plans the transforms and allocates the work arrays for the given per-axis kinds.
    pub fn with_kinds(grid: &Grid, kinds: [AxisKind; 3]) -> Self {
        let mut ffts = FftPlanner::new();
        let mut dcts = DctPlanner::new();
        let n = grid.n;
        let tx = LineTransform::new(n[0], kinds[0], &mut ffts, &mut dcts);
        let tz = LineTransform::new(n[2], kinds[2], &mut ffts, &mut dcts);
        let ty = (kinds[1] == AxisKind::Periodic)
            .then(|| LineTransform::new(n[1], AxisKind::Periodic, &mut ffts, &mut dcts));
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
            ky: kinds[1],
            b: vec![0.0; cells],
            a: vec![0.0; cells],
            scratch,
        }
    }

    /// The B-layout work array `[j][k][i]`: write f here before [`Self::solve`], read p after.
    pub fn rhs_mut(&mut self) -> &mut [f64] {
        &mut self.b
    }
    /// The solution in B layout `[j][k][i]` after [`Self::solve`].
    pub fn solution(&self) -> &[f64] {
        &self.b
    }
    /// Flat index in B layout of cell (i, j, k).
    pub fn b_index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.n[0] * (k + self.n[2] * j)
    }

    /// Solves ∇²p = f in place in the B array.
    pub fn solve(&mut self) {
        self.solve_helmholtz(0.0);
    }

    /// Solves ∇²p = f with f written plane by plane by `fill(j, plane)` (plane = the nx·nz
    /// values `[k][i]` of y index j in B layout) just before that plane is transformed, so
    /// the right-hand side is not stored and re-read; the solution is in the B array.
    pub fn solve_filled(&mut self, fill: impl Fn(usize, &mut [f64]) + Sync) {
        self.solve_inner(0.0, Some(&fill));
    }

    /// Solves (∇² − λ)x = f in place in the B array, λ ≥ 0 in 1/m².
    pub fn solve_helmholtz(&mut self, lambda: f64) {
        self.solve_inner(lambda, None::<&fn(usize, &mut [f64])>);
    }

    fn solve_inner<F: Fn(usize, &mut [f64]) + Sync>(&mut self, lambda: f64, fill: Option<&F>) {
        let shift = lambda * self.dx2;
        let ky = self.ky;
        let [nx, ny, nz] = self.n;
        let plane_b = nx * nz;
        let plane_a = nx * ny;
        let scale =
            self.dx2 / (self.tx.norm * self.tz.norm * self.ty.as_ref().map_or(1.0, |t| t.norm));
        let (tx, tz, ty) = (&self.tx, &self.tz, &self.ty);
        let per_b = ny.div_ceil(GROUPS);
        let per_a = nz.div_ceil(GROUPS);

        // 1. Forward x and z transforms on every x–z plane (B layout).
        self.b
            .par_chunks_mut(per_b * plane_b)
            .zip(self.scratch.par_iter_mut())
            .enumerate()
            .for_each(|(g, (chunk, s))| {
                for (jj, plane) in chunk.chunks_mut(plane_b).enumerate() {
                    if let Some(fill) = fill {
                        fill(g * per_b + jj, plane);
                    }
                    tx.lines(plane, nz, |r| r * nx, 1, true, s);
                    tz.lines(plane, nx, |c| c, nx, true, s);
                }
            });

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
                        None => {
                            thomas_plane(plane, &mut s.cprime, nx, ny, sx, sz[k] - shift, scale, ky)
                        }
                        Some(t) => {
                            t.lines(plane, nx, |c| c, nx, true, s);
                            for j in 0..ny {
                                let sy = t.sigma[j] + sz[k] - shift;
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

/// Thomas solve along y (rows of the x–y plane) for all x modes at once:
/// (p_{j−1} − 2p_j + p_{j+1}) + (σx + σz − λΔ²) p_j = scale·f_j with the end rows modified by
/// the ghost rule of `ky`. A singular (mean) mode gets 0 in the last row.
fn thomas_plane(
    d: &mut [f64],
    cp: &mut [f64],
    nx: usize,
    ny: usize,
    sx: &[f64],
    szk: f64,
    scale: f64,
    ky: AxisKind,
) {
    // Diagonal corrections at the low and high ends from the ghost rule.
    let (lo, hi) = match ky {
        AxisKind::Neumann => (1.0, 1.0),
        AxisKind::Dirichlet => (-1.0, -1.0),
        AxisKind::DirichletNeumann => (-1.0, 1.0),
        AxisKind::NeumannDirichlet => (1.0, -1.0),
        AxisKind::FaceDirichlet | AxisKind::Periodic => (0.0, 0.0),
    };
    let wall_row = ky == AxisKind::FaceDirichlet;
    for j in 0..ny {
        let ends = if j == 0 { lo } else { 0.0 } + if j == ny - 1 { hi } else { 0.0 };
        let base = -2.0 + ends + szk;
        if j == 0 && wall_row {
            // Row 0 is the wall face: x₀ = 0 (identity row, no coupling upward).
            d[..nx].fill(0.0);
            cp[..nx].fill(0.0);
            continue;
        }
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

    /// The paired FFT-based DCT-II / DCT-III equal rustdct's on every line, strided or not,
    /// an even or odd number of lines, to 1e-13 of the line's largest value.
    #[test]
    fn paired_dct_matches_rustdct() {
        let mut ffts = FftPlanner::new();
        let mut dcts = DctPlanner::new();
        for n in [4, 6, 8, 16, 24, 48, 80, 128] {
            let t = LineTransform::new(n, AxisKind::Neumann, &mut ffts, &mut dcts);
            assert!(matches!(t.kind, LineKind::Dct2Pairs { .. }), "n = {n}");
            let plain = dcts.plan_dct2(n);
            let (fs, ds) = t.scratch_len();
            let mut s = LineScratch {
                cplx: vec![Complex::new(0.0, 0.0); n],
                fft_scratch: vec![Complex::new(0.0, 0.0); fs],
                real: vec![0.0; n],
                dct_scratch: vec![0.0; ds.max(plain.get_scratch_len())],
                cprime: Vec::new(),
            };
            // (count, stride, first): `count` lines, line l at l·first + m·stride. Interleaved
            // columns (first 1, as the z transforms) and consecutive rows (first n + 2, stride
            // 1, as the x transforms, with a gap of two entries between rows).
            for (count, stride, first) in
                [(3, 4, 1), (4, 4, 1), (1, 1, 1), (2, 5, 1), (3, 1, n + 2)]
            {
                let at = |l: usize, m: usize| l * first + m * stride;
                let len = at(count - 1, n - 1) + 3;
                let x: Vec<f64> = (0..len).map(|i| pseudo(i + 7 * n)).collect();
                for forward in [true, false] {
                    let mut got = x.clone();
                    t.lines(&mut got, count, |l| l * first, stride, forward, &mut s);
                    let mut touched = vec![false; len];
                    for l in 0..count {
                        let mut line: Vec<f64> = (0..n).map(|m| x[at(l, m)]).collect();
                        let mut sc = vec![0.0; plain.get_scratch_len()];
                        if forward {
                            plain.process_dct2_with_scratch(&mut line, &mut sc);
                        } else {
                            plain.process_dct3_with_scratch(&mut line, &mut sc);
                        }
                        let big = line.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
                        for m in 0..n {
                            let d = (got[at(l, m)] - line[m]).abs();
                            assert!(d <= 1e-13 * big, "n {n} line {l} m {m} fwd {forward}: {d:e}");
                            touched[at(l, m)] = true;
                        }
                    }
                    // Entries between the lines are left alone.
                    for i in (0..len).filter(|&i| !touched[i]) {
                        assert_eq!(got[i], x[i], "entry {i} outside the lines changed");
                    }
                }
            }
        }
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

    /// (∇² − λ)u on the unknown faces of component `comp` (ghosts filled by the bc rules).
    fn check_velocity(n: [usize; 3], b: Boundaries, comp: usize) {
        let g = Grid::new(n, 0.1, [0.0; 3]).expect("valid grid");
        let lambda = 2.5 / (g.dx_m * g.dx_m);
        let mut u = (0..g.len()).map(|i| pseudo(i + 7)).collect::<Vec<_>>();
        bc::fill_velocity(&g, &b, comp, &mut u);
        let r = ops::face_ranges(&g, &b, comp);
        let s = g.strides();
        let inv = 1.0 / (g.dx_m * g.dx_m);
        let mut f = vec![0.0; g.len()];
        for kp in r[2].0..r[2].1 {
            for jp in r[1].0..r[1].1 {
                for ip in r[0].0..r[0].1 {
                    let c = ip + jp * s[1] + kp * s[2];
                    let lap: f64 = s.iter().map(|&o| u[c + o] + u[c - o] - 2.0 * u[c]).sum();
                    f[c] = lap * inv - lambda * u[c];
                }
            }
        }
        let mut solver = PoissonSolver::for_velocity(&g, &b, comp);
        ops::padded_to_b(&g, &f, 1.0, solver.rhs_mut());
        solver.solve_helmholtz(lambda);
        let mut q = vec![0.0; g.len()];
        ops::b_to_padded(&g, solver.solution(), 1.0, &mut q);
        let mut err = 0.0_f64;
        for kp in r[2].0..r[2].1 {
            for jp in r[1].0..r[1].1 {
                for ip in r[0].0..r[0].1 {
                    let c = ip + jp * s[1] + kp * s[2];
                    err = err.max((q[c] - u[c]).abs());
                }
            }
        }
        assert!(err < 1e-12, "{n:?} {b:?} component {comp}: max error {err:e}");
    }

    #[test]
    fn helmholtz_solver_inverts_each_velocity_component() {
        use BoundaryKind::*;
        let mixed =
            Boundaries { low: [NoSlip, NoSlip, FreeSlip], high: [FreeSlip, FreeSlip, NoSlip] };
        for b in [Boundaries::periodic(), Boundaries::sheet_flow(), Boundaries::closed_box(), mixed]
        {
            for comp in 0..3 {
                check_velocity([8, 6, 7], b, comp);
                check_velocity([5, 9, 6], b, comp);
            }
        }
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
