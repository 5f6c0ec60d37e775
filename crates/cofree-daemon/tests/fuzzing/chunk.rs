//! Fuzz target `chunk`: [`ChunkPayload::validate`] on arbitrary shared-memory bytes.
//!
//! Input format (`check_bytes`): 32 bytes of validation context, then the payload's bytes in
//! its documented layout (`CofreeActionChunk`, 23 608 bytes). A shorter payload part is laid
//! over a valid chunk, so that short inputs reach the later checks too; bytes beyond the
//! payload are ignored.
//!
//! | context offset | size | meaning |
//! |---|---|---|
//! | 0 | 8 | f64: `now - stamp` (now = that offset from the payload's stamp, or the offset itself where the sum is not finite) |
//! | 8 | 8 | u64: `last_seq` (used if flags bit 0) |
//! | 16 | 4 | u32: the model's `z_dim` (used if flags bit 1) |
//! | 20 | 4 | f32: `stale_after` (s; not finite or <= 0: 0.5) |
//! | 24 | 4 | f32: `future_tolerance` (s; not finite or < 0: 0.05) |
//! | 28 | 1 | flags |
//!
//! Properties: `validate` never panics; an accepted chunk holds exactly the payload's used
//! values, every one finite and within the documented bounds (mode, 1..=32 steps, 1..=4
//! beams, dt in (0, 1], 14 values per step, `z_dim` <= 4096 and the model's, `seq` after
//! `last_seq`, `stamp` within `[now - stale_after, now + future_tolerance]`), and survives
//! `from_chunk` + `validate` unchanged; a rejection has a stable code and number, a message,
//! and what it reports is true of the payload.

use cofree_core::kinematics::ChunkMode;
use cofree_core::pipeline::Chunk;
use cofree_daemon::ipc::{
    ACTION_WIDTH, CHUNK_MAGIC, ChunkPayload, MAX_BEAMS, MAX_HORIZON, MAX_Z_DIM, MODE_CARTESIAN,
    MODE_JOINT, PROTOCOL_VERSION, Rejection, ValidationContext,
};

use super::engine::{EDGE_F64, EDGE_U64, Rng, Target, mutate_bytes};

/// Bytes of the validation context at the start of an input.
pub const CTX_LEN: usize = 32;
/// Bytes of a payload.
pub const PAYLOAD_LEN: usize = std::mem::size_of::<ChunkPayload>();

// Field offsets of the documented layout (cofree-wire crate docs, cofree/vla.py).
const OFF_MAGIC: usize = 0;
const OFF_VERSION: usize = 4;
const OFF_SEQ: usize = 8;
const OFF_STAMP: usize = 16;
const OFF_TASK: usize = 24;
const OFF_MODE: usize = 28;
const OFF_HORIZON: usize = 32;
const OFF_BEAMS: usize = 36;
const OFF_DT: usize = 40;
const OFF_WIDTH: usize = 44;
const OFF_ACTIONS: usize = 48;
const OFF_Z_DIM: usize = 7216;
const OFF_RESERVED: usize = 7220;
const OFF_Z: usize = 7224;
const _: () = assert!(
    PAYLOAD_LEN == OFF_Z + 4 * MAX_Z_DIM,
    "layout changed: update the offsets"
);

/// A payload from its bytes, exactly as a subscriber sees what a publisher wrote into shared
/// memory: `bytes` (at most [`PAYLOAD_LEN`]) over the bytes of `base`.
pub fn payload_from_bytes(base: &ChunkPayload, bytes: &[u8]) -> Box<ChunkPayload> {
    let mut p = Box::new(*base);
    let n = bytes.len().min(PAYLOAD_LEN);
    // SAFETY: `ChunkPayload` is `#[repr(C)]` plain old data (the `ZeroCopySend` contract that
    // lets it live in shared memory): u32/u64/f32/f64 fields and arrays of them, no padding
    // (checked by the layout assertion above), so every byte pattern is a valid value. At
    // most `size_of::<ChunkPayload>()` bytes are copied into the boxed value, from a slice of
    // at least that many, and the two do not overlap.
    #[allow(unsafe_code)]
    unsafe {
        std::ptr::copy_nonoverlapping(bytes.as_ptr(), std::ptr::from_mut(&mut *p).cast::<u8>(), n);
    }
    p
}

/// The bytes of a payload (the reverse of [`payload_from_bytes`]).
pub fn payload_bytes(p: &ChunkPayload) -> Vec<u8> {
    let mut out = vec![0u8; PAYLOAD_LEN];
    // SAFETY: as in `payload_from_bytes`: plain old data without padding, so all of its
    // `PAYLOAD_LEN` bytes are initialised; `out` has that many and does not overlap it.
    #[allow(unsafe_code)]
    unsafe {
        std::ptr::copy_nonoverlapping(
            std::ptr::from_ref(p).cast::<u8>(),
            out.as_mut_ptr(),
            PAYLOAD_LEN,
        );
    }
    out
}

fn le_u32(d: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([d[at], d[at + 1], d[at + 2], d[at + 3]])
}

fn le_u64(d: &[u8], at: usize) -> u64 {
    let mut b = [0u8; 8];
    b.copy_from_slice(&d[at..at + 8]);
    u64::from_le_bytes(b)
}

/// The validation context of an input (its first [`CTX_LEN`] bytes, zero-padded) for a
/// payload stamped `stamp`.
pub fn context(ctx: &[u8], stamp: f64) -> ValidationContext {
    let mut c = [0u8; CTX_LEN];
    let n = ctx.len().min(CTX_LEN);
    c[..n].copy_from_slice(&ctx[..n]);
    let offset = f64::from_bits(le_u64(&c, 0));
    let now = if (stamp + offset).is_finite() {
        stamp + offset
    } else if offset.is_finite() {
        offset
    } else {
        1000.0
    };
    let stale = f32::from_bits(le_u32(&c, 20));
    let future = f32::from_bits(le_u32(&c, 24));
    let flags = c[28];
    ValidationContext {
        now,
        last_seq: (flags & 1 != 0).then(|| le_u64(&c, 8)),
        z_dim: (flags & 2 != 0).then(|| le_u32(&c, 16)),
        stale_after: if stale.is_finite() && stale > 0.0 {
            f64::from(stale)
        } else {
            0.5
        },
        future_tolerance: if future.is_finite() && future >= 0.0 {
            f64::from(future)
        } else {
            0.05
        },
        // the stream's session, the age of its last chunk (0 to 1.275 s, either side of
        // `stale_after`) and a small `max_seq_jump`, each when its flag bit is set
        session: if flags & 4 != 0 {
            u32::from(c[29]) | (u32::from(c[30]) << 8)
        } else {
            0
        },
        last_stamp: if flags & 8 != 0 {
            now - f64::from(c[31]) * 0.005
        } else {
            f64::NAN
        },
        max_seq_jump: if flags & 16 != 0 {
            u64::from(c[31])
        } else {
            ValidationContext::default().max_seq_jump
        },
    }
}

/// A valid chunk (joint mode, 2 beams of 16 steps, `z_dim` 8) stamped 1000 s with seq 10.
pub fn base_chunk() -> Chunk {
    chunk(10, 1000.0, ChunkMode::Joint, 2, 16, 8)
}

fn chunk(
    seq: u64,
    stamp: f64,
    mode: ChunkMode,
    beams: usize,
    horizon: usize,
    z_dim: usize,
) -> Chunk {
    Chunk {
        seq,
        stamp,
        task_id: 3,
        mode,
        dt: 1.0 / 30.0,
        horizon,
        beams,
        actions: (0..beams * horizon * ACTION_WIDTH)
            .map(|i| ((i % 97) as f64 - 48.0) * 0.01)
            .collect(),
        z: (0..z_dim).map(|i| (i % 13) as f32 * 0.125 - 0.5).collect(),
    }
}

/// Why an accepted chunk is wrong, if it is.
fn check_accepted(p: &ChunkPayload, ctx: &ValidationContext, c: &Chunk) -> Result<(), String> {
    let fail = |what: String| Err(format!("accepted chunk: {what}"));
    if p.magic != CHUNK_MAGIC || p.version != PROTOCOL_VERSION {
        return fail(format!("magic {:#x} version {}", p.magic, p.version));
    }
    let mode_ok = matches!(
        (p.mode, c.mode),
        (MODE_CARTESIAN, ChunkMode::Cartesian) | (MODE_JOINT, ChunkMode::Joint)
    );
    if !mode_ok {
        return fail(format!("mode code {} gave {:?}", p.mode, c.mode));
    }
    if p.width as usize != ACTION_WIDTH {
        return fail(format!("width {}", p.width));
    }
    if !(1..=MAX_HORIZON).contains(&c.horizon) || c.horizon != p.horizon as usize {
        return fail(format!("horizon {} (payload {})", c.horizon, p.horizon));
    }
    if !(1..=MAX_BEAMS).contains(&c.beams) || c.beams != p.beams as usize {
        return fail(format!("beams {} (payload {})", c.beams, p.beams));
    }
    if !(c.dt.is_finite() && c.dt > 0.0 && c.dt <= 1.0) || c.dt != f64::from(p.dt) {
        return fail(format!("dt {} (payload {})", c.dt, p.dt));
    }
    // the sequence rules bind only while the stream is live (its last chunk not older than
    // `stale_after`); a stale stream is re-baselined by any valid chunk
    let stream_stale = ctx.now - ctx.last_stamp > ctx.stale_after;
    let live = ctx.last_seq.filter(|_| !stream_stale);
    let breaks_stream = live.is_some_and(|last| {
        c.seq <= last
            || p.session != ctx.session
            || (ctx.max_seq_jump > 0 && c.seq - last > ctx.max_seq_jump)
    });
    if c.seq != p.seq || breaks_stream {
        return fail(format!(
            "seq {} session {} (payload {}, last {:?}, session {}, live {})",
            c.seq,
            p.session,
            p.seq,
            ctx.last_seq,
            ctx.session,
            live.is_some()
        ));
    }
    if c.task_id != p.task_id {
        return fail(format!("task_id {} (payload {})", c.task_id, p.task_id));
    }
    // a stamp ahead of `now` (within the tolerance) is taken as `now`
    if !c.stamp.is_finite()
        || c.stamp.to_bits() != p.stamp.min(ctx.now).to_bits()
        || ctx.now - c.stamp > ctx.stale_after
        || c.stamp - ctx.now > ctx.future_tolerance
    {
        return fail(format!(
            "stamp {} at now {} (stale_after {}, future {})",
            c.stamp, ctx.now, ctx.stale_after, ctx.future_tolerance
        ));
    }
    if c.actions.len() != c.beams * c.horizon * ACTION_WIDTH {
        return fail(format!(
            "{} actions for {} x {}",
            c.actions.len(),
            c.beams,
            c.horizon
        ));
    }
    let used = p.actions[..c.beams]
        .iter()
        .flat_map(|b| b[..c.horizon].iter().flatten());
    for (i, (&a, &raw)) in c.actions.iter().zip(used).enumerate() {
        if !a.is_finite() || a != f64::from(raw) {
            return fail(format!("actions[{i}] = {a} (payload {raw})"));
        }
    }
    let z_dim = p.z_dim as usize;
    if c.z.len() != z_dim || z_dim > MAX_Z_DIM || ctx.z_dim.is_some_and(|e| e != p.z_dim) {
        return fail(format!(
            "z of {} (payload z_dim {}, model {:?})",
            c.z.len(),
            p.z_dim,
            ctx.z_dim
        ));
    }
    for (i, (&z, &raw)) in c.z.iter().zip(&p.z[..z_dim]).enumerate() {
        if !z.is_finite() || z.to_bits() != raw.to_bits() {
            return fail(format!("z[{i}] = {z} (payload {raw})"));
        }
    }
    // the reverse conversion gives a payload that validates to the same chunk
    // (the session is the payload's, not the chunk's)
    let mut again = ChunkPayload::from_chunk(c)
        .map_err(|r| format!("accepted chunk does not convert back: {r}"))?;
    again.session = p.session;
    match again.validate(ctx) {
        Ok(back) if back == *c => Ok(()),
        Ok(back) => fail(format!("from_chunk + validate changed it: {back:?}")),
        Err(r) => fail(format!("from_chunk + validate rejects it: {r}")),
    }
}

fn used_action(p: &ChunkPayload, index: usize) -> Option<f32> {
    let (beams, horizon) = (p.beams as usize, p.horizon as usize);
    if index >= beams.min(MAX_BEAMS) * horizon.min(MAX_HORIZON) * ACTION_WIDTH {
        return None;
    }
    let (row, v) = (index / ACTION_WIDTH, index % ACTION_WIDTH);
    Some(p.actions[row / horizon][row % horizon][v])
}

/// Why a rejection is wrong, if it is.
fn check_rejected(p: &ChunkPayload, ctx: &ValidationContext, r: &Rejection) -> Result<(), String> {
    let code = r.code();
    let n = r.number() as usize;
    if n == 0 || n > Rejection::CODES.len() || Rejection::CODES[n - 1] != code {
        return Err(format!(
            "rejection {r:?}: number {n} does not give its code {code}"
        ));
    }
    if r.to_string().is_empty() {
        return Err(format!("rejection {r:?} has no message"));
    }
    let wrong = |what: &str| {
        Err(format!(
            "rejection {r:?} ({r}) is not true of the payload: {what}"
        ))
    };
    if let Rejection::BadMagic { found } = r
        && (*found != p.magic || p.magic == CHUNK_MAGIC)
    {
        return wrong("magic");
    }
    if let Rejection::UnsupportedVersion { found } = r
        && (*found != p.version || p.version == PROTOCOL_VERSION)
    {
        return wrong("version");
    }
    if let Rejection::BadMode { found } = r
        && (*found != p.mode || p.mode == MODE_CARTESIAN || p.mode == MODE_JOINT)
    {
        return wrong("mode");
    }
    if let Rejection::BadWidth { found } = r
        && (*found != p.width || p.width as usize == ACTION_WIDTH)
    {
        return wrong("width");
    }
    if let Rejection::BadHorizon { found } = r
        && (*found != p.horizon || (1..=MAX_HORIZON).contains(&(p.horizon as usize)))
    {
        return wrong("horizon");
    }
    if let Rejection::BadBeams { found } = r
        && (*found != p.beams || (1..=MAX_BEAMS).contains(&(p.beams as usize)))
    {
        return wrong("beams");
    }
    if let Rejection::BadDt { found } = r
        && (found.to_bits() != p.dt.to_bits() || (p.dt.is_finite() && p.dt > 0.0 && p.dt <= 1.0))
    {
        return wrong("dt");
    }
    if let Rejection::BadZDim { found, expected } = r {
        let ok = match expected {
            Some(e) => *found == p.z_dim && Some(*e) == ctx.z_dim && *e != p.z_dim,
            None => *found == p.z_dim && p.z_dim as usize > MAX_Z_DIM,
        };
        if !ok {
            return wrong("z_dim");
        }
    }
    if let Rejection::Replayed { seq, .. } = r
        && *seq != p.seq
    {
        return wrong("seq");
    }
    if let Rejection::Stale { stamp, age, limit } = r
        && (stamp.to_bits() != p.stamp.to_bits()
            || age.partial_cmp(limit) != Some(std::cmp::Ordering::Greater))
    {
        return wrong("stale");
    }
    if let Rejection::FromFuture {
        stamp,
        ahead,
        tolerance,
    } = r
        && (stamp.to_bits() != p.stamp.to_bits()
            || ahead.partial_cmp(tolerance) != Some(std::cmp::Ordering::Greater))
    {
        return wrong("from the future");
    }
    if let Rejection::NonFinite {
        field,
        index,
        value,
    } = r
    {
        let found = match *field {
            "stamp" => Some(p.stamp),
            "actions" => used_action(p, *index).map(f64::from),
            "z" => (*index < (p.z_dim as usize).min(MAX_Z_DIM)).then(|| f64::from(p.z[*index])),
            _ => None,
        };
        match found {
            Some(v) if !v.is_finite() && !value.is_finite() => {}
            _ => return wrong("non-finite value"),
        }
    }
    Ok(())
}

/// The property on one input (format: module docs), laid over `base`. `Ok` carries the
/// outcome: `None` accepted, `Some(number)` rejected with that [`Rejection::number`].
pub fn check_bytes(base: &ChunkPayload, data: &[u8]) -> Result<Option<u32>, String> {
    let (ctx_bytes, payload) = data.split_at(data.len().min(CTX_LEN));
    let p = payload_from_bytes(base, payload);
    let ctx = context(ctx_bytes, p.stamp);
    let checked = match p.validate(&ctx) {
        Ok(c) => check_accepted(&p, &ctx, &c).map(|()| None),
        Err(r) => check_rejected(&p, &ctx, &r).map(|()| Some(r.number())),
    };
    checked.map_err(|e| format!("{e}\npayload {p:?}\ncontext {ctx:?}"))
}

/// The `chunk` target of the stable engine.
pub struct ChunkTarget {
    base: Box<ChunkPayload>,
    accepted: u64,
    rejected: [u64; 16],
}

impl ChunkTarget {
    /// A target over the base chunk.
    pub fn new() -> ChunkTarget {
        let base =
            ChunkPayload::from_chunk(&base_chunk()).unwrap_or_else(|r| panic!("base chunk: {r}"));
        ChunkTarget {
            base,
            accepted: 0,
            rejected: [0; 16],
        }
    }
}

/// A context (bytes) that accepts a payload stamped `stamp` with `seq` and `z_dim`.
fn accepting_context(seq: u64, z_dim: u32) -> [u8; CTX_LEN] {
    let mut c = [0u8; CTX_LEN];
    c[0..8].copy_from_slice(&0.01f64.to_le_bytes());
    c[8..16].copy_from_slice(&seq.wrapping_sub(1).to_le_bytes());
    c[16..20].copy_from_slice(&z_dim.to_le_bytes());
    c[20..24].copy_from_slice(&0.5f32.to_le_bytes());
    c[24..28].copy_from_slice(&0.05f32.to_le_bytes());
    c[28] = if seq > 0 { 3 } else { 2 };
    c
}

fn put(data: &mut [u8], at: usize, bytes: &[u8]) {
    data[at..at + bytes.len()].copy_from_slice(bytes);
}

impl Target for ChunkTarget {
    const NAME: &'static str = "chunk";
    const MAX_LEN: usize = CTX_LEN + PAYLOAD_LEN;

    fn seeds(&self) -> Vec<Vec<u8>> {
        let shapes = [
            (ChunkMode::Joint, 2, 16, 8),
            (ChunkMode::Cartesian, 1, 1, 0),
            (ChunkMode::Cartesian, 4, 32, 4096),
            (ChunkMode::Joint, 3, 7, 512),
            (ChunkMode::Joint, 1, 32, 1),
        ];
        shapes
            .iter()
            .enumerate()
            .map(|(i, &(mode, beams, horizon, z_dim))| {
                let seq = [10, 0, u64::MAX - 1, 1 << 40, 7][i];
                let c = chunk(seq, 1000.0 + i as f64, mode, beams, horizon, z_dim);
                let p = ChunkPayload::from_chunk(&c).unwrap_or_else(|r| panic!("seed {i}: {r}"));
                let mut v = accepting_context(seq, z_dim as u32).to_vec();
                v.extend_from_slice(&payload_bytes(&p));
                v
            })
            .collect()
    }

    fn generate(&mut self, rng: &mut Rng, seeds: &[Vec<u8>], out: &mut Vec<u8>) {
        out.extend_from_slice(rng.pick(seeds).as_slice());
        let p = CTX_LEN;
        for _ in 0..1 + rng.below(3) {
            match rng.below(12) {
                // a header field set to an edge value or flipped
                0 | 1 => {
                    let (at, size) = *rng.pick(&[
                        (OFF_MAGIC, 4),
                        (OFF_VERSION, 4),
                        (OFF_SEQ, 8),
                        (OFF_TASK, 4),
                        (OFF_MODE, 4),
                        (OFF_HORIZON, 4),
                        (OFF_BEAMS, 4),
                        (OFF_WIDTH, 4),
                        (OFF_Z_DIM, 4),
                        (OFF_RESERVED, 4),
                    ]);
                    if rng.one_in(2) {
                        let v = rng.pick(&EDGE_U64).to_le_bytes();
                        put(out, p + at, &v[..size]);
                    } else {
                        out[p + at + rng.below(size)] ^= 1 << rng.below(8);
                    }
                }
                // shape fields near their bounds
                2 => {
                    let (at, values): (usize, &[u32]) = *rng.pick(&[
                        (OFF_HORIZON, &[0, 1, 2, 31, 32, 33, 64][..]),
                        (OFF_BEAMS, &[0, 1, 2, 3, 4, 5, 8][..]),
                        (OFF_MODE, &[0, 1, 2, u32::MAX][..]),
                        (OFF_WIDTH, &[13, 14, 15, 0][..]),
                        (OFF_Z_DIM, &[0, 1, 8, 512, 4095, 4096, 4097, u32::MAX][..]),
                    ]);
                    put(out, p + at, &rng.pick(values).to_le_bytes());
                }
                // dt edges
                3 => {
                    let dt = *rng.pick(&[
                        0.0f32,
                        -0.0,
                        1.0,
                        f32::from_bits(1.0f32.to_bits() + 1),
                        f32::MIN_POSITIVE,
                        f32::from_bits(1),
                        -1.0 / 30.0,
                        f32::NAN,
                        f32::INFINITY,
                        f32::NEG_INFINITY,
                    ]);
                    put(out, p + OFF_DT, &dt.to_le_bytes());
                }
                // stamp edges
                4 => put(out, p + OFF_STAMP, &rng.pick(&EDGE_F64).to_le_bytes()),
                // a non-finite or huge value in an action or z, used or not
                5 | 6 => {
                    let v = *rng.pick(&[
                        f32::NAN,
                        f32::INFINITY,
                        f32::NEG_INFINITY,
                        f32::MAX,
                        -f32::MAX,
                        f32::from_bits(0x7FC0_0001),
                        f32::from_bits(1),
                    ]);
                    let at = if rng.one_in(2) {
                        OFF_ACTIONS + 4 * rng.below(MAX_BEAMS * MAX_HORIZON * ACTION_WIDTH)
                    } else {
                        OFF_Z + 4 * rng.below(MAX_Z_DIM)
                    };
                    put(out, p + at, &v.to_le_bytes());
                }
                // the context: now at or next to the stale / future limits
                7 => {
                    let stale = f64::from(f32::from_bits(le_u32(out, 20)));
                    let future = f64::from(f32::from_bits(le_u32(out, 24)));
                    let off = *rng.pick(&[
                        stale,
                        future.mul_add(-1.0, 0.0),
                        0.0,
                        -0.0,
                        stale * 1.000001,
                        -future * 1.000001,
                        1e300,
                        -1e300,
                        f64::NAN,
                    ]);
                    let off = if rng.one_in(3) {
                        f64::from_bits(
                            off.to_bits()
                                .wrapping_add(rng.below(3) as u64)
                                .wrapping_sub(1),
                        )
                    } else {
                        off
                    };
                    put(out, 0, &off.to_le_bytes());
                }
                // the context: last_seq around the payload's seq, or absent
                8 => {
                    let seq = le_u64(out, p + OFF_SEQ);
                    let last =
                        *rng.pick(&[seq, seq.wrapping_sub(1), seq.wrapping_add(1), 0, u64::MAX]);
                    put(out, 8, &last.to_le_bytes());
                    out[28] ^= if rng.one_in(4) { 1 } else { 0 };
                }
                // the context: the model's z_dim, limits, flags
                9 => {
                    let z = le_u32(out, p + OFF_Z_DIM);
                    let e = *rng.pick(&[
                        z,
                        z.wrapping_add(1),
                        z.wrapping_sub(1),
                        4096,
                        4097,
                        u32::MAX,
                    ]);
                    put(out, 16, &e.to_le_bytes());
                    let s = *rng.pick(&[0.5f32, 0.0, -1.0, 1e-30, 1e30, f32::NAN, f32::INFINITY]);
                    put(out, 20 + 4 * rng.below(2), &s.to_le_bytes());
                    out[28] ^= 1 << rng.below(2);
                }
                // generic byte mutations of the header and context
                10 => {
                    let mut head = out[..p + OFF_ACTIONS].to_vec();
                    mutate_bytes(rng, &mut head, p + OFF_ACTIONS);
                    let n = head.len().min(p + OFF_ACTIONS);
                    out[..n].copy_from_slice(&head[..n]);
                }
                // a short input: the rest comes from the base chunk
                _ => {
                    let n = rng.below(out.len());
                    out.truncate(n);
                    break;
                }
            }
        }
    }

    fn check(&mut self, data: &[u8]) -> Result<(), String> {
        match check_bytes(&self.base, data)? {
            None => self.accepted += 1,
            Some(n) => self.rejected[(n as usize).min(15)] += 1,
        }
        Ok(())
    }

    fn summary(&self) -> String {
        let rejected: Vec<String> = self
            .rejected
            .iter()
            .enumerate()
            .filter(|(_, n)| **n > 0)
            .map(|(i, n)| {
                format!(
                    "{}={n}",
                    Rejection::CODES
                        .get(i.wrapping_sub(1))
                        .copied()
                        .unwrap_or("other")
                )
            })
            .collect();
        format!(
            "accepted {}, rejected {}",
            self.accepted,
            rejected.join(" ")
        )
    }
}
