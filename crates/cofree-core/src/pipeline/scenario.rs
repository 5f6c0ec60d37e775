//! A reference scenario on the shipped dual PiPER for examples, tests and replay checks:
//! both arms reaching forward and slightly inwards (tools ~0.25 m apart), and Cartesian
//! chunks that move the tools towards each other until the gate has to act.

use super::step::Chunk;
use crate::kinematics::ChunkMode;

/// Steps per reference chunk.
pub const HORIZON: usize = 16;
/// Control period of the reference chunks (s).
pub const DT: f64 = 1.0 / 30.0;
/// Jaw target of the reference chunks (m, half open).
pub const JAW: f64 = 0.02;

/// The start configuration: left `[-0.3, 1.2, -1.0, 0, 0.5, 0]`, right
/// `[0.3, 1.2, -1.0, 0, -0.5, 0]` (rad), both gripper joints at [`JAW`].
pub fn reach_pose() -> Vec<f64> {
    let mut q = vec![0.0; 14];
    q[..6].copy_from_slice(&[-0.3, 1.2, -1.0, 0.0, 0.5, 0.0]);
    q[6..12].copy_from_slice(&[0.3, 1.2, -1.0, 0.0, -0.5, 0.0]);
    q[12] = JAW;
    q[13] = JAW;
    q
}

/// A Cartesian chunk of [`HORIZON`] steps in which the left tool moves along -y and the
/// right tool along +y (towards each other) at `speed` m/s (negative: apart), jaws at
/// [`JAW`], with the visual code `z`.
pub fn converging_chunk(seq: u64, stamp: f64, speed: f64, z: Vec<f32>) -> Chunk {
    let width = 14;
    let mut actions = vec![0.0; HORIZON * width];
    for row in actions.chunks_exact_mut(width) {
        row[1] = -speed * DT; // left dy
        row[6] = JAW;
        row[7 + 1] = speed * DT; // right dy
        row[13] = JAW;
    }
    Chunk {
        seq,
        stamp,
        task_id: 0,
        mode: ChunkMode::Cartesian,
        dt: DT,
        horizon: HORIZON,
        beams: 1,
        actions,
        z,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunk_layout() {
        let c = converging_chunk(3, 0.5, 0.15, vec![1.0]);
        assert_eq!(c.actions.len(), HORIZON * 14);
        assert_eq!(c.actions[1], -0.15 * DT);
        assert_eq!(c.actions[8], 0.15 * DT);
        assert_eq!((c.seq, c.stamp, c.z.as_slice()), (3, 0.5, &[1.0f32][..]));
        assert_eq!(reach_pose()[4], 0.5);
    }
}
