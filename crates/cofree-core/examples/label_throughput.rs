//! Quick single-thread label throughput (see benches/ for the criterion version).
#[path = "../benches/common.rs"]
mod common;
use cofree_core::clearance::LabelConfig;
use cofree_core::kinematics::{ChunkMode, TrajectoryConfig};
use std::time::Instant;

fn main() {
    let c = common::checker();
    let robot = c.robot().clone();
    println!("bodies {} pairs {}", c.num_bodies(), c.pairs().count());
    for (mode, data) in [
        (ChunkMode::Joint, common::joint_chunks(&robot, 20000, 7)),
        (ChunkMode::Cartesian, common::cartesian_chunks(&robot, if std::env::args().any(|a| a == "joint") { 0 } else { 5000 }, 9)),
    ] {
        let mut s = c.label_scratch();
        let (tc, lc) = (TrajectoryConfig::default(), LabelConfig::default());
        let t = Instant::now();
        let mut coll = 0;
        let mut feas = 0;
        for (q0, ch) in &data {
            let l = c.label_chunk(q0, ch, mode, common::DT, &tc, &lc, &mut s).unwrap();
            coll += l.collision as usize;
            feas += l.feasible as usize;
        }
        let dt = t.elapsed().as_secs_f64();
        println!("{mode:?}: {:.0} chunks/s, collision {:.2}, feasible {:.2}", data.len() as f64 / dt, coll as f64 / data.len() as f64, feas as f64 / data.len() as f64);
    }
}
