//! The physics of peers/liggghts/in.lattice_drop in a reduced 32.4 mm periodic box (931
//! spheres of 5 mm on a 5.2 mm lattice, 40 000 steps of 15 µs): after settling, bed height and
//! mean coordination number agree within 2 % with LIGGGHTS 3.8 run on the same reduced input in
//! the same test. Needs the `liggghts` binary (`apt-get install -y liggghts`); fails otherwise.

use coupler::verify::{Size, lattice_drop};

#[test]
fn lattice_drop_agrees_with_liggghts() {
    let checks = lattice_drop::run(Size::Test)
        .expect("case runs (is LIGGGHTS installed? apt-get install -y liggghts)");
    tests::assert_all_pass(&checks);
}
