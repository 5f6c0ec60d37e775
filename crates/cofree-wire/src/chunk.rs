//! Validation of a received chunk (every field, the sequence rules) and the reverse
//! conversion for publishers.

use cofree_core::kinematics::ChunkMode;
use cofree_core::pipeline::{Chunk, sequence_refused};

use crate::{
    ACTION_WIDTH, CHUNK_MAGIC, ChunkPayload, DEFAULT_FUTURE_TOLERANCE_S, DEFAULT_MAX_SEQ_JUMP,
    MAX_BEAMS, MAX_HORIZON, MAX_Z_DIM, MODE_CARTESIAN, MODE_JOINT, PROTOCOL_VERSION, Rejection,
};

/// What a chunk is validated against (the sequence fields describe the stream: see the
/// crate docs' sequence rules).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ValidationContext {
    /// Current time (s, `CLOCK_MONOTONIC`).
    pub now: f64,
    /// Sequence number of the last accepted chunk (None: no stream yet).
    pub last_seq: Option<u64>,
    /// Session of the last accepted chunk.
    pub session: u32,
    /// Stamp (as taken) of the last accepted chunk (s; NaN: unknown, never stale).
    pub last_stamp: f64,
    /// Largest accepted forward step of `seq` (0: unbounded).
    pub max_seq_jump: u64,
    /// The risk model's embedding size (None: any up to [`MAX_Z_DIM`]).
    pub z_dim: Option<u32>,
    /// Oldest accepted stamp: `now - stamp > stale_after` is rejected (s).
    pub stale_after: f64,
    /// Newest accepted stamp: `stamp - now > future_tolerance` is rejected (s).
    pub future_tolerance: f64,
}

impl Default for ValidationContext {
    /// No stream yet, any `z_dim`, the default tolerances at `now` = 0.
    fn default() -> Self {
        ValidationContext {
            now: 0.0,
            last_seq: None,
            session: 0,
            last_stamp: f64::NAN,
            max_seq_jump: DEFAULT_MAX_SEQ_JUMP,
            z_dim: None,
            stale_after: 0.5,
            future_tolerance: DEFAULT_FUTURE_TOLERANCE_S,
        }
    }
}

fn mode_from_code(mode: u32) -> Option<ChunkMode> {
    match mode {
        MODE_CARTESIAN => Some(ChunkMode::Cartesian),
        MODE_JOINT => Some(ChunkMode::Joint),
        _ => None,
    }
}

/// The `mode` code of a [`ChunkMode`].
pub fn mode_code(mode: ChunkMode) -> u32 {
    match mode {
        ChunkMode::Cartesian => MODE_CARTESIAN,
        ChunkMode::Joint => MODE_JOINT,
    }
}

impl ChunkPayload {
    /// All zero (not valid: magic and version unset).
    pub const ZEROED: ChunkPayload = ChunkPayload {
        magic: 0,
        version: 0,
        seq: 0,
        stamp: 0.0,
        task_id: 0,
        mode: 0,
        horizon: 0,
        beams: 0,
        dt: 0.0,
        width: 0,
        actions: [[[0.0; ACTION_WIDTH]; MAX_HORIZON]; MAX_BEAMS],
        z_dim: 0,
        session: 0,
        z: [0.0; MAX_Z_DIM],
    };

    /// Checks the chunk (every field that is used is read once) and converts it.
    ///
    /// Order of the checks (the first failing one is reported): magic, version, mode,
    /// width, horizon, beams, dt, z_dim, stamp finite, stamp not in the future, stamp not
    /// stale, the sequence rules (session, replay, jump; module docs), actions finite, z
    /// finite. The returned chunk's stamp is at most `ctx.now` (a stamp ahead within the
    /// tolerance is taken as now).
    pub fn validate(&self, ctx: &ValidationContext) -> Result<Chunk, Rejection> {
        if self.magic != CHUNK_MAGIC {
            return Err(Rejection::BadMagic { found: self.magic });
        }
        if self.version != PROTOCOL_VERSION {
            return Err(Rejection::UnsupportedVersion {
                found: self.version,
            });
        }
        let mode = mode_from_code(self.mode).ok_or(Rejection::BadMode { found: self.mode })?;
        if self.width as usize != ACTION_WIDTH {
            return Err(Rejection::BadWidth { found: self.width });
        }
        let horizon = self.horizon as usize;
        if !(1..=MAX_HORIZON).contains(&horizon) {
            return Err(Rejection::BadHorizon {
                found: self.horizon,
            });
        }
        let beams = self.beams as usize;
        if !(1..=MAX_BEAMS).contains(&beams) {
            return Err(Rejection::BadBeams { found: self.beams });
        }
        let dt = self.dt;
        if !(dt.is_finite() && dt > 0.0 && dt <= 1.0) {
            return Err(Rejection::BadDt { found: dt });
        }
        let z_dim = self.z_dim;
        match ctx.z_dim {
            Some(e) if e != z_dim => {
                return Err(Rejection::BadZDim {
                    found: z_dim,
                    expected: Some(e),
                });
            }
            _ if z_dim as usize > MAX_Z_DIM => {
                return Err(Rejection::BadZDim {
                    found: z_dim,
                    expected: None,
                });
            }
            _ => {}
        }
        let seq = self.seq;
        let stamp = self.stamp;
        if !stamp.is_finite() {
            return Err(Rejection::NonFinite {
                field: "stamp",
                index: 0,
                value: stamp,
            });
        }
        let ahead = stamp - ctx.now;
        if ahead > ctx.future_tolerance {
            return Err(Rejection::FromFuture {
                stamp,
                ahead,
                tolerance: ctx.future_tolerance,
            });
        }
        if -ahead > ctx.stale_after {
            return Err(Rejection::Stale {
                stamp,
                age: -ahead,
                limit: ctx.stale_after,
            });
        }
        let stream_stale = ctx.now - ctx.last_stamp > ctx.stale_after;
        if let Some(last) = ctx.last_seq
            && !stream_stale
        {
            if self.session != ctx.session {
                return Err(Rejection::ForeignSession {
                    session: self.session,
                    active: ctx.session,
                });
            }
            // the step's own rule (one definition)
            if let Some(last) = sequence_refused(Some(last), seq, stream_stale) {
                return Err(Rejection::Replayed { seq, last });
            }
            if ctx.max_seq_jump > 0 && seq - last > ctx.max_seq_jump {
                return Err(Rejection::SeqJump {
                    seq,
                    last,
                    max: ctx.max_seq_jump,
                });
            }
        }
        let mut actions = Vec::with_capacity(beams * horizon * ACTION_WIDTH);
        for beam in &self.actions[..beams] {
            for row in &beam[..horizon] {
                for &v in row {
                    if !v.is_finite() {
                        return Err(Rejection::NonFinite {
                            field: "actions",
                            index: actions.len(),
                            value: f64::from(v),
                        });
                    }
                    actions.push(f64::from(v));
                }
            }
        }
        let z = self.z[..z_dim as usize].to_vec();
        if let Some(i) = z.iter().position(|v| !v.is_finite()) {
            return Err(Rejection::NonFinite {
                field: "z",
                index: i,
                value: f64::from(z[i]),
            });
        }
        Ok(Chunk {
            seq,
            stamp: stamp.min(ctx.now),
            task_id: self.task_id,
            mode,
            dt: f64::from(dt),
            horizon,
            beams,
            actions,
            z,
        })
    }

    /// The payload of `chunk` (the reverse of [`ChunkPayload::validate`], for tests and
    /// publishers; actions and dt are rounded to f32). Fails where the chunk does not fit
    /// (too many beams or steps, wrong action count, `z` too long).
    pub fn from_chunk(chunk: &Chunk) -> Result<Box<ChunkPayload>, Rejection> {
        if !(1..=MAX_HORIZON).contains(&chunk.horizon) {
            return Err(Rejection::BadHorizon {
                found: u32::try_from(chunk.horizon).unwrap_or(u32::MAX),
            });
        }
        if !(1..=MAX_BEAMS).contains(&chunk.beams) {
            return Err(Rejection::BadBeams {
                found: u32::try_from(chunk.beams).unwrap_or(u32::MAX),
            });
        }
        let n = chunk.beams * chunk.horizon;
        if chunk.actions.len() != n * ACTION_WIDTH {
            // the action count does not make whole 14-wide rows of beams x horizon
            let width = chunk.actions.len() / n.max(1);
            return Err(Rejection::BadWidth {
                found: u32::try_from(width).unwrap_or(u32::MAX),
            });
        }
        if chunk.z.len() > MAX_Z_DIM {
            return Err(Rejection::BadZDim {
                found: u32::try_from(chunk.z.len()).unwrap_or(u32::MAX),
                expected: None,
            });
        }
        let mut p = Box::new(ChunkPayload::ZEROED);
        p.magic = CHUNK_MAGIC;
        p.version = PROTOCOL_VERSION;
        p.seq = chunk.seq;
        p.stamp = chunk.stamp;
        p.task_id = chunk.task_id;
        p.mode = mode_code(chunk.mode);
        p.horizon = chunk.horizon as u32;
        p.beams = chunk.beams as u32;
        p.dt = chunk.dt as f32;
        p.width = ACTION_WIDTH as u32;
        for (i, row) in chunk.actions.chunks_exact(ACTION_WIDTH).enumerate() {
            let (b, s) = (i / chunk.horizon, i % chunk.horizon);
            for (dst, &v) in p.actions[b][s].iter_mut().zip(row) {
                *dst = v as f32;
            }
        }
        p.z_dim = chunk.z.len() as u32;
        p.z[..chunk.z.len()].copy_from_slice(&chunk.z);
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::REJECTION_SLOTS;
    use crate::testing::pattern_chunk as chunk;

    fn ctx(now: f64) -> ValidationContext {
        ValidationContext {
            now,
            last_seq: None,
            z_dim: Some(8),
            stale_after: 0.5,
            future_tolerance: 0.05,
            ..ValidationContext::default()
        }
    }

    #[test]
    fn validate_round_trip() {
        let c = chunk(7, 10.0, 3, 16, 8);
        let p = ChunkPayload::from_chunk(&c).unwrap();
        let back = p.validate(&ctx(10.1)).unwrap();
        // f64 -> f32 -> f64: exact for these values; dt rounds
        assert_eq!(back.actions, c.actions);
        assert_eq!(back.z, c.z);
        assert_eq!(
            (
                back.seq,
                back.stamp,
                back.task_id,
                back.mode,
                back.horizon,
                back.beams
            ),
            (7, 10.0, 3, ChunkMode::Joint, 16, 3)
        );
        assert!((back.dt - c.dt).abs() < 1e-8);
        // any z_dim when the model does not say
        let any = ValidationContext {
            z_dim: None,
            ..ctx(10.1)
        };
        assert!(p.validate(&any).is_ok());
        // beam b, step s lands at [b][s]
        assert_eq!(
            p.actions[2][15][13],
            c.actions[(2 * 16 + 15) * 14 + 13] as f32
        );
        // unused rows are not read: garbage there is fine
        let mut q = p.clone();
        q.actions[3][0][0] = f32::NAN;
        q.actions[0][20][0] = f32::NAN;
        q.z[100] = f32::NAN;
        assert!(q.validate(&ctx(10.1)).is_ok());
        assert!(format!("{q:?}").contains("seq: 7"));
    }

    #[test]
    fn every_rejection_code() {
        let base = ChunkPayload::from_chunk(&chunk(7, 10.0, 2, 8, 8)).unwrap();
        let now = 10.1;
        let case = |f: &dyn Fn(&mut ChunkPayload), c: ValidationContext| {
            let mut p = base.clone();
            f(&mut p);
            p.validate(&c).unwrap_err()
        };
        let mut seen = Vec::new();
        let mut check = |r: Rejection, code: &str, needle: &str| {
            assert_eq!(r.code(), code, "{r}");
            assert!(r.to_string().contains(needle), "`{r}` lacks `{needle}`");
            assert_eq!(Rejection::CODES[r.number() as usize - 1], code);
            seen.push(r.number());
        };
        check(
            case(&|p| p.magic = 1, ctx(now)),
            "bad_magic",
            "magic 0x00000001",
        );
        check(
            case(&|p| p.version = 9, ctx(now)),
            "unsupported_version",
            "version 9",
        );
        check(case(&|p| p.mode = 2, ctx(now)), "bad_mode", "mode 2");
        check(case(&|p| p.width = 13, ctx(now)), "bad_width", "width 13");
        check(
            case(&|p| p.horizon = 0, ctx(now)),
            "bad_horizon",
            "horizon 0",
        );
        check(
            case(&|p| p.horizon = 33, ctx(now)),
            "bad_horizon",
            "horizon 33",
        );
        check(case(&|p| p.beams = 0, ctx(now)), "bad_beams", "beams 0");
        check(case(&|p| p.beams = 5, ctx(now)), "bad_beams", "beams 5");
        check(case(&|p| p.dt = f32::NAN, ctx(now)), "bad_dt", "dt NaN");
        check(case(&|p| p.dt = 0.0, ctx(now)), "bad_dt", "dt 0");
        check(case(&|p| p.dt = 2.0, ctx(now)), "bad_dt", "dt 2");
        check(
            case(&|p| p.z_dim = 9, ctx(now)),
            "bad_z_dim",
            "z_dim 9 is not the model's 8",
        );
        check(
            case(
                &|p| p.z_dim = 5000,
                ValidationContext {
                    z_dim: None,
                    ..ctx(now)
                },
            ),
            "bad_z_dim",
            "z_dim 5000 above 4096",
        );
        check(
            case(
                &|_| {},
                ValidationContext {
                    last_seq: Some(7),
                    ..ctx(now)
                },
            ),
            "replayed_seq",
            "seq 7 not after the last accepted 7",
        );
        check(
            case(
                &|_| {},
                ValidationContext {
                    last_seq: Some(9),
                    ..ctx(now)
                },
            ),
            "replayed_seq",
            "seq 7",
        );
        check(
            case(&|p| p.stamp = f64::INFINITY, ctx(now)),
            "non_finite",
            "stamp[0] is inf",
        );
        check(
            case(&|p| p.stamp = 10.2, ctx(10.0)),
            "from_future",
            "in the future",
        );
        check(case(&|_| {}, ctx(10.6)), "stale", "0.600 s old");
        check(
            case(&|p| p.actions[1][2][3] = f32::NAN, ctx(now)),
            "non_finite",
            &format!("actions[{}] is NaN", (8 + 2) * 14 + 3),
        );
        check(
            case(&|p| p.actions[0][0][0] = f32::NEG_INFINITY, ctx(now)),
            "non_finite",
            "actions[0] is -inf",
        );
        check(
            case(&|p| p.z[7] = f32::NAN, ctx(now)),
            "non_finite",
            "z[7] is NaN",
        );
        let stream = ValidationContext {
            last_seq: Some(5),
            session: 7,
            last_stamp: 10.0,
            ..ctx(now)
        };
        check(
            case(&|_| {}, stream),
            "foreign_session",
            "session 0x00000000 while session 0x00000007",
        );
        check(
            case(&|p| (p.session, p.seq) = (7, 5 + (1 << 40)), stream),
            "seq_jump",
            "is more than 65536 after the last accepted 5",
        );
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(
            seen,
            (1..=14).collect::<Vec<u32>>(),
            "every rejection code covered"
        );
        assert_eq!(Rejection::CODES.len(), 14);
        assert!(Rejection::CODES.len() <= REJECTION_SLOTS);
        // within the tolerances: accepted
        assert!(base.validate(&ctx(10.5)).is_ok());
        assert!(base.validate(&ctx(9.96)).is_ok());
        assert!(
            base.validate(&ValidationContext {
                last_seq: Some(6),
                ..ctx(now)
            })
            .is_ok()
        );
    }

    #[test]
    fn from_chunk_rejects_what_does_not_fit() {
        assert_eq!(
            ChunkPayload::from_chunk(&chunk(1, 0.0, 5, 8, 8))
                .unwrap_err()
                .code(),
            "bad_beams"
        );
        assert_eq!(
            ChunkPayload::from_chunk(&chunk(1, 0.0, 1, 33, 8))
                .unwrap_err()
                .code(),
            "bad_horizon"
        );
        assert_eq!(
            ChunkPayload::from_chunk(&chunk(1, 0.0, 1, 8, 5000))
                .unwrap_err()
                .code(),
            "bad_z_dim"
        );
        let mut c = chunk(1, 0.0, 1, 8, 8);
        c.actions.pop();
        assert_eq!(
            ChunkPayload::from_chunk(&c).unwrap_err().code(),
            "bad_width"
        );
    }

    /// A chunk stamped ahead of the clock is handed on with the clock's time, so the step
    /// times it (and its staleness) from its arrival.
    #[test]
    fn future_stamp_is_taken_as_now() {
        let p = ChunkPayload::from_chunk(&chunk(1, 10.04, 1, 8, 8)).unwrap();
        assert_eq!(p.validate(&ctx(10.0)).unwrap().stamp, 10.0);
        assert_eq!(p.validate(&ctx(10.1)).unwrap().stamp, 10.04);
        assert_eq!(p.validate(&ctx(9.9)).unwrap_err().code(), "from_future");
    }
}
