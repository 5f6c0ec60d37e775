/* cofree_wire.h: the chunk, status and held-object payloads between a VLA process and
 * cofreed, as they travel over iceoryx2 shared memory (publish-subscribe services
 * "cofree/chunks", "cofree/status" and "cofree/objects" by default, and the event service
 * "cofree/chunks/notify" a publisher notifies after each chunk). Generated from the
 * cofree-wire crate (cheader.rs) by `COFREE_BLESS=1 cargo test -p cofree-wire
 * c_header`; do not edit. Little-endian, no implicit padding. iceoryx2 matches a
 * service on the payload's type name (the struct's name below), size and alignment:
 * declare the payload type with that name. Field meanings and the sequence rules:
 * README.md, section cofreed, "From C, C++ or another language". */
#ifndef COFREE_WIRE_H
#define COFREE_WIRE_H

#include <stddef.h>
#include <stdint.h>

#if defined(__cplusplus)
#define COFREE_STATIC_ASSERT(c, m) static_assert(c, m)
#define COFREE_ALIGNOF(t) alignof(t)
#else
#define COFREE_STATIC_ASSERT(c, m) _Static_assert(c, m)
#define COFREE_ALIGNOF(t) _Alignof(t)
#endif

/** `magic` of a chunk: "CFCH" little-endian. */
#define COFREE_CHUNK_MAGIC 0x48434643u
/** `version` of a chunk. */
#define COFREE_PROTOCOL_VERSION 1u
/** `magic` of a status: "CFST" little-endian. */
#define COFREE_STATUS_MAGIC 0x54534643u
/** `version` of a status. */
#define COFREE_STATUS_VERSION 4u
/** Beams per chunk at most (beam 0 is the nominal plan). */
#define COFREE_MAX_BEAMS 4
/** Steps per beam at most. */
#define COFREE_MAX_HORIZON 32
/** Values per step: `width` must be this. */
#define COFREE_ACTION_WIDTH 14
/** Length of `z` at most. */
#define COFREE_MAX_Z_DIM 4096
/** Entries of the status's `q`. */
#define COFREE_STATUS_DOF 14
/** Entries of `rejected_by_reason`. */
#define COFREE_REJECTION_SLOTS 16
/** `last_seq` before any chunk was accepted. */
#define COFREE_NO_SEQ 0xFFFFFFFFFFFFFFFFull
/** `mode`: per arm dx dy dz (m), rx ry rz (rad), gripper (m). */
#define COFREE_MODE_CARTESIAN 0u
/** `mode`: absolute joints, left j1..j6, right j1..j6, left gripper, right gripper. */
#define COFREE_MODE_JOINT 1u
/** Status flag: the arms hold. */
#define COFREE_FLAG_HOLD 1u
/** Status flag: a firmware fault. */
#define COFREE_FLAG_FAULT 2u
/** Status flag: shadow mode (decisions logged, commands not gated). */
#define COFREE_FLAG_SHADOW 4u
/** Status flag: an arm's joint feedback is lost. */
#define COFREE_FLAG_FEEDBACK_LOST 8u
/** Status flag: the decision log cannot write. */
#define COFREE_FLAG_LOG_DEGRADED 16u
/** Default tolerance of a stamp ahead of the daemon's clock (s). */
#define COFREE_DEFAULT_FUTURE_TOLERANCE_S 0.05
/** Largest configurable future tolerance (s). */
#define COFREE_MAX_FUTURE_TOLERANCE_S 0.5
/** Default largest accepted jump of `seq`. */
#define COFREE_DEFAULT_MAX_SEQ_JUMP 65536ull
/** `magic` of a held-object declaration: "CFOB" little-endian. */
#define COFREE_OBJECTS_MAGIC 0x424F4643u
/** `version` of a held-object declaration. */
#define COFREE_OBJECTS_VERSION 1u
/** Held-object `kind`: the gripper holds nothing. */
#define COFREE_OBJECT_NONE 0u
/** Held-object `kind`: a box, `size` = full extents x, y, z (m). */
#define COFREE_OBJECT_BOX 1u
/** Held-object `kind`: a sphere, `size[0]` = radius (m). */
#define COFREE_OBJECT_SPHERE 2u
/** Held-object `kind`: a cylinder along its z axis, `size` = radius, length (m). */
#define COFREE_OBJECT_CYLINDER 3u
/** Held-object `kind`: a capsule along its z axis, `size` = radius, segment length (m). */
#define COFREE_OBJECT_CAPSULE 4u
/** Held-object flag: the two objects are the two grasps of one object (or a cap on its pen). */
#define COFREE_OBJECTS_FLAG_JOINED 1u
/** Largest held-object dimension and tool-frame offset (m). */
#define COFREE_MAX_OBJECT_EXTENT_M 1.0f

/** Gate state codes (`state` of the status). */
#define COFREE_STATE_NORMAL 0u
#define COFREE_STATE_SCALED 1u
#define COFREE_STATE_RECOVERING 2u
#define COFREE_STATE_HOLD 3u
#define COFREE_STATE_FAULT 4u
#define COFREE_STATE_BRAKING 5u

/** Decision reason codes (`reason` of the status). */
#define COFREE_REASON_LOW_RISK 0u
#define COFREE_REASON_RISK_SCALED 1u
#define COFREE_REASON_RISK_ABOVE_BLOCK 2u
#define COFREE_REASON_GEOMETRY_FLOOR 3u
#define COFREE_REASON_INFEASIBLE 4u
#define COFREE_REASON_RECOVERING 5u
#define COFREE_REASON_RESUMED 6u
#define COFREE_REASON_RISK_SATURATED 7u
#define COFREE_REASON_RECOVERY_FAILED 8u
#define COFREE_REASON_NO_CHUNK 9u
#define COFREE_REASON_STALE_CHUNK 10u
#define COFREE_REASON_CHUNK_EXHAUSTED 11u
#define COFREE_REASON_CHUNK_REJECTED 12u
#define COFREE_REASON_FEEDBACK_LOST 13u
#define COFREE_REASON_ESTIMATOR_ERROR 14u
#define COFREE_REASON_SHADOW_MODE 15u
#define COFREE_REASON_OPERATOR_HOLD 16u
#define COFREE_REASON_AWAITING_RESUME 17u
#define COFREE_REASON_UNGATED 18u
#define COFREE_REASON_INVALID_INPUT 19u
#define COFREE_REASON_ARM_EMERGENCY_STOP 20u
#define COFREE_REASON_ARM_COLLISION 21u
#define COFREE_REASON_JOINT_COMM_FAULT 22u
#define COFREE_REASON_DRIVER_FAULT 23u
#define COFREE_REASON_JOINT_LIMIT_FAULT 24u
#define COFREE_REASON_ARM_FAULT 25u
#define COFREE_REASON_ARM_NOT_COMMANDABLE 26u
#define COFREE_REASON_BRAKING 27u
#define COFREE_REASON_STALLED 28u
#define COFREE_REASON_GEOMETRY_ERROR 29u

/** Chunk rejection numbers (`last_rejection`; `rejected_by_reason[n - 1]`). */
#define COFREE_REJECTION_BAD_MAGIC 1u
#define COFREE_REJECTION_UNSUPPORTED_VERSION 2u
#define COFREE_REJECTION_BAD_MODE 3u
#define COFREE_REJECTION_BAD_WIDTH 4u
#define COFREE_REJECTION_BAD_HORIZON 5u
#define COFREE_REJECTION_BAD_BEAMS 6u
#define COFREE_REJECTION_BAD_DT 7u
#define COFREE_REJECTION_BAD_Z_DIM 8u
#define COFREE_REJECTION_NON_FINITE 9u
#define COFREE_REJECTION_REPLAYED_SEQ 10u
#define COFREE_REJECTION_STALE 11u
#define COFREE_REJECTION_FROM_FUTURE 12u
#define COFREE_REJECTION_FOREIGN_SESSION 13u
#define COFREE_REJECTION_SEQ_JUMP 14u

/** `CofreeActionChunk`: 23608 bytes, alignment 8. */
typedef struct CofreeActionChunk {
    uint32_t magic; /* offset 0 */
    uint32_t version; /* offset 4 */
    uint64_t seq; /* offset 8 */
    double stamp; /* offset 16 */
    uint32_t task_id; /* offset 24 */
    uint32_t mode; /* offset 28 */
    uint32_t horizon; /* offset 32 */
    uint32_t beams; /* offset 36 */
    float dt; /* offset 40 */
    uint32_t width; /* offset 44 */
    float actions[4][32][14]; /* offset 48 */
    uint32_t z_dim; /* offset 7216 */
    uint32_t session; /* offset 7220 */
    float z[4096]; /* offset 7224 */
} CofreeActionChunk;
COFREE_STATIC_ASSERT(offsetof(CofreeActionChunk, magic) == 0, "CofreeActionChunk.magic offset");
COFREE_STATIC_ASSERT(offsetof(CofreeActionChunk, version) == 4, "CofreeActionChunk.version offset");
COFREE_STATIC_ASSERT(offsetof(CofreeActionChunk, seq) == 8, "CofreeActionChunk.seq offset");
COFREE_STATIC_ASSERT(offsetof(CofreeActionChunk, stamp) == 16, "CofreeActionChunk.stamp offset");
COFREE_STATIC_ASSERT(offsetof(CofreeActionChunk, task_id) == 24, "CofreeActionChunk.task_id offset");
COFREE_STATIC_ASSERT(offsetof(CofreeActionChunk, mode) == 28, "CofreeActionChunk.mode offset");
COFREE_STATIC_ASSERT(offsetof(CofreeActionChunk, horizon) == 32, "CofreeActionChunk.horizon offset");
COFREE_STATIC_ASSERT(offsetof(CofreeActionChunk, beams) == 36, "CofreeActionChunk.beams offset");
COFREE_STATIC_ASSERT(offsetof(CofreeActionChunk, dt) == 40, "CofreeActionChunk.dt offset");
COFREE_STATIC_ASSERT(offsetof(CofreeActionChunk, width) == 44, "CofreeActionChunk.width offset");
COFREE_STATIC_ASSERT(offsetof(CofreeActionChunk, actions) == 48, "CofreeActionChunk.actions offset");
COFREE_STATIC_ASSERT(offsetof(CofreeActionChunk, z_dim) == 7216, "CofreeActionChunk.z_dim offset");
COFREE_STATIC_ASSERT(offsetof(CofreeActionChunk, session) == 7220, "CofreeActionChunk.session offset");
COFREE_STATIC_ASSERT(offsetof(CofreeActionChunk, z) == 7224, "CofreeActionChunk.z offset");
COFREE_STATIC_ASSERT(sizeof(CofreeActionChunk) == 23608, "CofreeActionChunk size");
COFREE_STATIC_ASSERT(COFREE_ALIGNOF(CofreeActionChunk) == 8, "CofreeActionChunk alignment");

/** `CofreeStatus`: 440 bytes, alignment 8. */
typedef struct CofreeStatus {
    uint32_t magic; /* offset 0 */
    uint32_t version; /* offset 4 */
    uint64_t cycle; /* offset 8 */
    double stamp; /* offset 16 */
    uint32_t state; /* offset 24 */
    uint32_t reason; /* offset 28 */
    float risk; /* offset 32 */
    float clearance_m; /* offset 36 */
    float alpha; /* offset 40 */
    uint32_t flags; /* offset 44 */
    uint64_t last_seq; /* offset 48 */
    uint64_t chunks_rejected; /* offset 56 */
    uint64_t overruns; /* offset 64 */
    uint64_t chunks_skipped; /* offset 72 */
    uint32_t last_rejection; /* offset 80 */
    uint32_t session; /* offset 84 */
    double q[14]; /* offset 88 */
    double feedback_stamp[2]; /* offset 200 */
    double feedback_age_s[2]; /* offset 216 */
    uint64_t chunks_received; /* offset 232 */
    uint64_t chunks_accepted; /* offset 240 */
    uint64_t chunks_lost; /* offset 248 */
    uint64_t rejected_by_reason[16]; /* offset 256 */
    uint64_t chunks_dropped; /* offset 384 */
    float step_time_ms[4]; /* offset 392 */
    float publish_to_can_ms[4]; /* offset 408 */
    float period_error_ms[4]; /* offset 424 */
} CofreeStatus;
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, magic) == 0, "CofreeStatus.magic offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, version) == 4, "CofreeStatus.version offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, cycle) == 8, "CofreeStatus.cycle offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, stamp) == 16, "CofreeStatus.stamp offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, state) == 24, "CofreeStatus.state offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, reason) == 28, "CofreeStatus.reason offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, risk) == 32, "CofreeStatus.risk offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, clearance_m) == 36, "CofreeStatus.clearance_m offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, alpha) == 40, "CofreeStatus.alpha offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, flags) == 44, "CofreeStatus.flags offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, last_seq) == 48, "CofreeStatus.last_seq offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, chunks_rejected) == 56, "CofreeStatus.chunks_rejected offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, overruns) == 64, "CofreeStatus.overruns offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, chunks_skipped) == 72, "CofreeStatus.chunks_skipped offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, last_rejection) == 80, "CofreeStatus.last_rejection offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, session) == 84, "CofreeStatus.session offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, q) == 88, "CofreeStatus.q offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, feedback_stamp) == 200, "CofreeStatus.feedback_stamp offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, feedback_age_s) == 216, "CofreeStatus.feedback_age_s offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, chunks_received) == 232, "CofreeStatus.chunks_received offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, chunks_accepted) == 240, "CofreeStatus.chunks_accepted offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, chunks_lost) == 248, "CofreeStatus.chunks_lost offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, rejected_by_reason) == 256, "CofreeStatus.rejected_by_reason offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, chunks_dropped) == 384, "CofreeStatus.chunks_dropped offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, step_time_ms) == 392, "CofreeStatus.step_time_ms offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, publish_to_can_ms) == 408, "CofreeStatus.publish_to_can_ms offset");
COFREE_STATIC_ASSERT(offsetof(CofreeStatus, period_error_ms) == 424, "CofreeStatus.period_error_ms offset");
COFREE_STATIC_ASSERT(sizeof(CofreeStatus) == 440, "CofreeStatus size");
COFREE_STATIC_ASSERT(COFREE_ALIGNOF(CofreeStatus) == 8, "CofreeStatus alignment");

/** `CofreeHeldObjects`: 112 bytes, alignment 8. */
typedef struct CofreeHeldObjects {
    uint32_t magic; /* offset 0 */
    uint32_t version; /* offset 4 */
    uint64_t seq; /* offset 8 */
    double stamp; /* offset 16 */
    uint32_t session; /* offset 24 */
    uint32_t flags; /* offset 28 */
    uint32_t kind[2]; /* offset 32 */
    float size[2][3]; /* offset 40 */
    float pose[2][6]; /* offset 64 */
} CofreeHeldObjects;
COFREE_STATIC_ASSERT(offsetof(CofreeHeldObjects, magic) == 0, "CofreeHeldObjects.magic offset");
COFREE_STATIC_ASSERT(offsetof(CofreeHeldObjects, version) == 4, "CofreeHeldObjects.version offset");
COFREE_STATIC_ASSERT(offsetof(CofreeHeldObjects, seq) == 8, "CofreeHeldObjects.seq offset");
COFREE_STATIC_ASSERT(offsetof(CofreeHeldObjects, stamp) == 16, "CofreeHeldObjects.stamp offset");
COFREE_STATIC_ASSERT(offsetof(CofreeHeldObjects, session) == 24, "CofreeHeldObjects.session offset");
COFREE_STATIC_ASSERT(offsetof(CofreeHeldObjects, flags) == 28, "CofreeHeldObjects.flags offset");
COFREE_STATIC_ASSERT(offsetof(CofreeHeldObjects, kind) == 32, "CofreeHeldObjects.kind offset");
COFREE_STATIC_ASSERT(offsetof(CofreeHeldObjects, size) == 40, "CofreeHeldObjects.size offset");
COFREE_STATIC_ASSERT(offsetof(CofreeHeldObjects, pose) == 64, "CofreeHeldObjects.pose offset");
COFREE_STATIC_ASSERT(sizeof(CofreeHeldObjects) == 112, "CofreeHeldObjects size");
COFREE_STATIC_ASSERT(COFREE_ALIGNOF(CofreeHeldObjects) == 8, "CofreeHeldObjects alignment");

#endif /* COFREE_WIRE_H */
