//! AgileX PiPER CAN stack, in layers: `protocol` (pure frame encode/decode).
