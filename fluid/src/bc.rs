//! Ghost-layer filling for periodic, no-slip and free-slip faces (velocity, scalars).

use rayon::prelude::*;

use crate::grid::{Axis, Boundaries, BoundaryKind, Grid};

/// What a ghost value is, relative to the first interior value.
#[derive(Clone, Copy)]
enum Rule {
    /// Copy from the other side of the box.
    Periodic,
    /// Mirror: ghost = +interior (Neumann, zero gradient at the wall).
    Even,
    /// Anti-mirror: ghost = −interior (value 0 on the wall).
    Odd,
    /// Wall-normal velocity on a wall axis: wall faces 0 and n set to 0, ghost below = −face 1.
    NormalWall,
}

fn rule_cell(kind: BoundaryKind, tangential_velocity: bool) -> Rule {
    match kind {
        BoundaryKind::Periodic => Rule::Periodic,
        BoundaryKind::NoSlip if tangential_velocity => Rule::Odd,
        _ => Rule::Even,
    }
}

/// Fills the ghosts of one axis, over the whole padded extent of the other two axes (so that
/// filling x, then y, then z gives correct edges and corners).
fn fill_axis(g: &Grid, f: &mut [f64], axis: Axis, low: Rule, high: Rule) {
    let n = g.n[axis.index()];
    let s = g.strides();
    let p = g.padded();
    let st = s[axis.index()];
    let apply = |f: &mut [f64], base: usize| {
        let at = |m: usize| base + m * st;
        match low {
            Rule::Periodic => f[at(0)] = f[at(n)],
            Rule::Even => f[at(0)] = f[at(1)],
            Rule::Odd => f[at(0)] = -f[at(1)],
            Rule::NormalWall => {
                f[at(1)] = 0.0;
                f[at(0)] = -f[at(2)];
            }
        }
        match high {
            Rule::Periodic => f[at(n + 1)] = f[at(1)],
            Rule::Even => f[at(n + 1)] = f[at(n)],
            Rule::Odd => f[at(n + 1)] = -f[at(n)],
            Rule::NormalWall => f[at(n + 1)] = 0.0,
        }
    };
    match axis {
        // z-lines cross planes: whole contiguous planes at once.
        Axis::Z => fill_blocks(f, s[2], n, low, high),
        // y-lines inside one z-plane: contiguous rows, parallel over z-planes.
        Axis::Y => f.par_chunks_mut(s[2]).for_each(|plane| fill_blocks(plane, s[1], n, low, high)),
        Axis::X => {
            f.par_chunks_mut(s[2]).for_each(|plane| {
                for j in 0..p[1] {
                    apply(plane, j * s[1]);
                }
            });
        }
    }
}

/// The rules of [`fill_axis`] applied to whole blocks: `f` holds blocks 0..n+2 of `block`
/// values (block m = padded index m along the axis), element by element as `apply` does.
fn fill_blocks(f: &mut [f64], block: usize, n: usize, low: Rule, high: Rule) {
    let at = |m: usize| m * block..(m + 1) * block;
    let neg = |f: &mut [f64], dst: usize, src: usize| {
        let (d, s) = if dst < src {
            let (a, b) = f.split_at_mut(src * block);
            (&mut a[dst * block..][..block], &b[..block])
        } else {
            let (a, b) = f.split_at_mut(dst * block);
            (&mut b[..block], &a[src * block..][..block])
        };
        for (d, s) in d.iter_mut().zip(s) {
            *d = -s;
        }
    };
    match low {
        Rule::Periodic => f.copy_within(at(n), 0),
        Rule::Even => f.copy_within(at(1), 0),
        Rule::Odd => neg(f, 0, 1),
        Rule::NormalWall => {
            f[at(1)].fill(0.0);
            neg(f, 0, 2);
        }
    }
    match high {
        Rule::Periodic => f.copy_within(at(1), (n + 1) * block),
        Rule::Even => f.copy_within(at(n), (n + 1) * block),
        Rule::Odd => neg(f, n + 1, n),
        Rule::NormalWall => f[at(n + 1)].fill(0.0),
    }
}

/// Fills the ghosts of velocity component `comp` (0 = u on x-faces, …).
pub fn fill_velocity(g: &Grid, b: &Boundaries, comp: usize, f: &mut [f64]) {
    for axis in Axis::ALL {
        let a = axis.index();
        let (lo, hi) = if a == comp && !b.is_periodic(axis) {
            (Rule::NormalWall, Rule::NormalWall)
        } else {
            (rule_cell(b.low[a], a != comp), rule_cell(b.high[a], a != comp))
        };
        fill_axis(g, f, axis, lo, hi);
    }
}

/// Fills the ghosts of a cell-centred scalar (pressure, density, ν_t): periodic copy or mirror.
pub fn fill_scalar(g: &Grid, b: &Boundaries, f: &mut [f64]) {
    for axis in Axis::ALL {
        let a = axis.index();
        fill_axis(g, f, axis, rule_cell(b.low[a], false), rule_cell(b.high[a], false));
    }
}
