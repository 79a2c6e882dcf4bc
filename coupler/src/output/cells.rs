//! Cell-centred velocity from the MAC face velocities: the mean of the two faces of each cell.
//!
//! Component a of cell (i, j, k) is ½(u_a at its low face + u_a at its high face). On a
//! periodic axis the high face of the last cell is face 0 (read directly, so stale ghost slots
//! do not matter); on a wall axis faces 0 and n are the walls, where the normal velocity is 0.

use fluid::{Axis, Boundaries, Grid};

use crate::CouplerError;

/// Fills `out[a][c]` (a = 0, 1, 2; c = i + nx (j + ny k), compact, x fastest) with the
/// cell-centred velocity of the face field `faces` (padded layout of `grid`). No allocation.
pub fn cell_velocity(
    grid: &Grid,
    bounds: &Boundaries,
    faces: &[Vec<f64>; 3],
    out: &mut [Vec<f64>; 3],
) -> Result<(), CouplerError> {
    for a in Axis::ALL {
        if faces[a.index()].len() != grid.len() {
            return Err(CouplerError::InvalidInput {
                what: format!("velocity component {a:?}"),
                detail: format!(
                    "{} values, the grid's padded layout needs {} (Grid::len)",
                    faces[a.index()].len(),
                    grid.len()
                ),
            });
        }
        if out[a.index()].len() != grid.cells() {
            return Err(CouplerError::InvalidInput {
                what: "cell-velocity scratch".into(),
                detail: format!(
                    "{} values, need {} (Grid::cells)",
                    out[a.index()].len(),
                    grid.cells()
                ),
            });
        }
    }
    let [nx, ny, nz] = grid.n;
    for a in Axis::ALL {
        let ai = a.index();
        let n_a = grid.n[ai];
        let periodic = bounds.is_periodic(a);
        let f = &faces[ai];
        let o = &mut out[ai];
        let face = |l: [usize; 3]| -> f64 {
            let m = l[ai];
            if periodic {
                let mut l = l;
                l[ai] = m % n_a;
                f[grid.index(l[0], l[1], l[2])]
            } else if m == 0 || m == n_a {
                0.0
            } else {
                f[grid.index(l[0], l[1], l[2])]
            }
        };
        let mut c = 0;
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let lo = [i, j, k];
                    let mut hi = lo;
                    hi[ai] += 1;
                    o[c] = 0.5 * (face(lo) + face(hi));
                    c += 1;
                }
            }
        }
    }
    Ok(())
}

/// Copies the cell values of a padded cell-centred field (pressure, density) into a compact
/// array (x fastest). `what` names the field in the error. No allocation.
pub fn compact_cells(
    grid: &Grid,
    what: &str,
    padded: &[f64],
    out: &mut [f64],
) -> Result<(), CouplerError> {
    if padded.len() != grid.len() || out.len() != grid.cells() {
        return Err(CouplerError::InvalidInput {
            what: what.into(),
            detail: format!(
                "{} values (scratch {}); the grid's padded layout needs {} (Grid::len), scratch {} (Grid::cells)",
                padded.len(),
                out.len(),
                grid.len(),
                grid.cells()
            ),
        });
    }
    let [nx, ny, nz] = grid.n;
    let mut c = 0;
    for k in 0..nz {
        for j in 0..ny {
            let row = grid.index(0, j, k);
            out[c..c + nx].copy_from_slice(&padded[row..row + nx]);
            c += nx;
        }
    }
    Ok(())
}
