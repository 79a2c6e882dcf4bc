//! VTK output for ParaView: the .vti and .vtp files are well-formed XML (parsed by python3's
//! standard-library xml.etree), every binary DataArray decodes (UInt64 byte-count header, then
//! little-endian values) to exactly the values given (cell-centred velocity = mean of the two
//! faces), and the .pvd collections are valid and list every step after each append.
//! Needs python3 (standard library only); fails with that hint if it is missing.

mod output_common;

use std::path::Path;
use std::process::Command;

use coupler::output::{FluidFields, Particles, VtkSeries};
use fluid::{Axis, Boundaries, FluidState, Grid};
use output_common::scratch;

/// Parses `path` with xml.etree and prints JSON: root attributes, and for every DataArray its
/// name, type, component count and decoded values.
const READER: &str = r#"
import sys, json, base64, struct, xml.etree.ElementTree as ET
root = ET.parse(sys.argv[1]).getroot()
out = {"type": root.get("type"), "arrays": {}, "datasets": [], "attrs": {}}
for e in root.iter():
    if e.tag in ("ImageData", "Piece", "PolyData"):
        out["attrs"][e.tag] = dict(e.attrib)
    if e.tag == "DataSet":
        out["datasets"].append(dict(e.attrib))
    if e.tag == "DataArray":
        name, fmt, ty = e.get("Name"), e.get("format"), e.get("type")
        if fmt == "ascii":
            vals = [float(v) for v in e.text.split()]
        else:
            raw = base64.b64decode(e.text.strip())
            (nbytes,) = struct.unpack("<Q", raw[:8])
            assert nbytes == len(raw) - 8, (name, nbytes, len(raw))
            code = {"Float64": "d", "Int64": "q"}[ty]
            vals = list(struct.unpack("<%d%s" % (nbytes // 8, code), raw[8:]))
        out["arrays"][name] = {"type": ty, "comps": int(e.get("NumberOfComponents", "1")), "values": vals}
print(json.dumps(out))
"#;

fn read(path: &Path) -> serde_json::Value {
    let o = Command::new("python3")
        .arg("-c")
        .arg(READER)
        .arg(path)
        .output()
        .expect("python3 must be installed (standard library only) to check the VTK files");
    assert!(
        o.status.success(),
        "{} does not parse: {}",
        path.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).expect("reader prints JSON")
}

fn values(v: &serde_json::Value, name: &str) -> Vec<f64> {
    v["arrays"][name]["values"]
        .as_array()
        .unwrap_or_else(|| panic!("array {name} present"))
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

#[test]
fn fluid_and_particle_files_parse_and_pvd_is_valid_after_each_append() {
    let grid = Grid::new([4, 3, 2], 0.01, [0.1, 0.0, -0.01]).expect("grid");
    let b = Boundaries::sheet_flow();
    let mut st = FluidState::at_rest(&grid, 1000.0);
    st.velocity_m_s.set_from(&grid, |a, p| match a {
        Axis::X => 1.0 + 10.0 * p[0],
        Axis::Y => p[0] + 2.0 * p[2],
        Axis::Z => 3.0 * p[1],
    });
    // Wall faces of v (j = 0 and j = ny) hold 0, as the solver keeps them.
    for k in 0..2 {
        for i in 0..4 {
            st.velocity_m_s.c[1][grid.index(i, 0, k)] = 0.0;
        }
    }
    let mut occ = vec![0.0; grid.len()];
    for k in 0..2 {
        for j in 0..3 {
            for i in 0..4 {
                let id = grid.index(i, j, k);
                st.pressure_pa[id] = (i + 10 * j + 100 * k) as f64;
                st.density_kg_m3[id] = 1000.0 + j as f64;
                occ[id] = 0.25 * i as f64;
            }
        }
    }
    let dir = scratch("vtk");
    let mut s = VtkSeries::new(&dir).expect("series");
    for step in 0..3 {
        let t = 0.1 * step as f64;
        let fields = FluidFields::from_state(&st, Some(&occ));
        let path = s.write_fluid(t, &grid, &b, &fields).expect("vti");
        let v = read(&path);
        assert_eq!(v["type"], "ImageData");
        assert_eq!(v["attrs"]["ImageData"]["WholeExtent"], "0 4 0 3 0 2");
        assert_eq!(values(&v, "TimeValue"), vec![t]);
        let vel = values(&v, "velocity_m_s");
        assert_eq!(vel.len(), 3 * 24);
        let (p, rho, phi) =
            (values(&v, "pressure_pa"), values(&v, "density_kg_m3"), values(&v, "occupancy"));
        let mut c = 0;
        for k in 0..2 {
            for j in 0..3 {
                for i in 0..4 {
                    let x = grid.cell_centre_m(i, j, k);
                    // u linear in x (periodic wrap at the last cell: its high face is face 0).
                    let xf = |ii: usize| 1.0 + 10.0 * grid.face_centre_m(Axis::X, ii % 4, j, k)[0];
                    let u = 0.5 * (xf(i) + xf(i + 1));
                    let vf = |jj: usize| if jj == 0 || jj == 3 { 0.0 } else { x[0] + 2.0 * x[2] };
                    let vy = 0.5 * (vf(j) + vf(j + 1));
                    let w = 3.0 * x[1];
                    for (q, want) in [u, vy, w].into_iter().enumerate() {
                        assert!(
                            (vel[3 * c + q] - want).abs() < 1e-12,
                            "cell {i},{j},{k} comp {q}: {} vs {want}",
                            vel[3 * c + q]
                        );
                    }
                    assert_eq!(p[c], (i + 10 * j + 100 * k) as f64);
                    assert_eq!(rho[c], 1000.0 + j as f64);
                    assert_eq!(phi[c], 0.25 * i as f64);
                    c += 1;
                }
            }
        }
        let pvd = read(s.fluid_pvd());
        assert_eq!(pvd["type"], "Collection");
        let ds = pvd["datasets"].as_array().expect("datasets");
        assert_eq!(ds.len(), step + 1, "fluid.pvd lists every step so far");
        for d in ds {
            let f = d["file"].as_str().expect("file");
            assert!(dir.join(f).is_file(), "{f} exists");
        }

        // Particles.
        let pos = [0.1, 0.2, 0.3, 0.4, 0.5 + t, 0.6];
        let vel = [1.0, 2.0, 3.0, -1.0, -2.0, -3.0];
        let parts = Particles {
            positions_m: &pos,
            diameters_m: &[0.005, 0.015],
            classes: &[0, 2],
            velocities_m_s: Some(&vel),
        };
        let path = s.write_particles(t, &parts, 3).expect("vtp");
        let v = read(&path);
        assert_eq!(v["type"], "PolyData");
        assert_eq!(v["attrs"]["Piece"]["NumberOfPoints"], "2");
        assert_eq!(values(&v, "Points"), pos.to_vec());
        assert_eq!(values(&v, "diameter_m"), vec![0.005, 0.015]);
        assert_eq!(values(&v, "radius_m"), vec![0.0025, 0.0075]);
        assert_eq!(values(&v, "class"), vec![0.0, 2.0]);
        assert_eq!(values(&v, "velocity_m_s"), vel.to_vec());
        assert_eq!(values(&v, "connectivity"), vec![0.0, 1.0]);
        assert_eq!(values(&v, "offsets"), vec![1.0, 2.0]);
        let pvd = read(s.particles_pvd());
        assert_eq!(pvd["datasets"].as_array().expect("datasets").len(), step + 1);
        assert_eq!(
            pvd["datasets"][step]["timestep"].as_str().and_then(|x| x.parse::<f64>().ok()),
            Some(t)
        );
    }
    // Time going backwards and wrong lengths are errors, and leave the .pvd as it was.
    let fields = FluidFields::from_state(&st, Some(&occ[..5]));
    assert!(s.write_fluid(0.5, &grid, &b, &fields).is_err());
    assert!(s.write_fluid(0.0, &grid, &b, &FluidFields::from_state(&st, None)).is_err());
    assert_eq!(read(s.fluid_pvd())["datasets"].as_array().expect("datasets").len(), 3);
    // No temporary files are left behind.
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .expect("dir")
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}
