//! Errors of the geometry core.

use std::path::PathBuf;

/// Everything that can go wrong while loading a robot model or evaluating geometry.
///
/// Variants carry the facts needed to fix the input (file, element, value, limit).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CoreError {
    /// A model file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file that failed.
        path: PathBuf,
        /// The underlying IO error.
        #[source]
        source: std::io::Error,
    },
    /// The URDF could not be parsed.
    #[error("invalid URDF {path}: {message}")]
    Urdf {
        /// The URDF file (or `<string>`).
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// The SRDF could not be parsed or names something the URDF lacks.
    #[error("invalid SRDF {path}: {message}")]
    Srdf {
        /// The SRDF file (or `<string>`).
        path: PathBuf,
        /// What is wrong, naming the element.
        message: String,
    },
    /// A link named in the configuration does not exist in the URDF.
    #[error("unknown link `{link}` in {path}")]
    UnknownLink {
        /// The missing link.
        link: String,
        /// The URDF file.
        path: PathBuf,
    },
    /// The URDF's links do not form a tree rooted at one link.
    #[error("URDF {path}: {message}")]
    NotATree {
        /// The URDF file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The chain from base to tip is not a serial chain of the model.
    #[error("arm `{arm}`: {message}")]
    BadChain {
        /// Which arm ("left" or "right").
        arm: &'static str,
        /// What is wrong.
        message: String,
    },
    /// A movable joint has no usable limits.
    #[error(
        "joint `{joint}` in {path} has no usable <limit> (lower < upper, velocity > 0 required)"
    )]
    MissingLimits {
        /// The joint.
        joint: String,
        /// The URDF file.
        path: PathBuf,
    },
    /// A collision element uses geometry this crate does not support.
    #[error("link `{link}` in {path}: unsupported collision geometry: {message}")]
    UnsupportedGeometry {
        /// The link holding the element.
        link: String,
        /// The URDF file.
        path: PathBuf,
        /// What is unsupported.
        message: String,
    },
    /// An input array has the wrong length.
    #[error("{what}: expected length {expected}, got {got}")]
    Shape {
        /// The argument.
        what: &'static str,
        /// The expected length.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// An input holds NaN or infinity.
    #[error("{what}: non-finite value at index {index}")]
    NonFinite {
        /// The argument.
        what: &'static str,
        /// The first bad index.
        index: usize,
    },
    /// An argument is outside its valid range.
    #[error("{what}: {message}")]
    InvalidArgument {
        /// The argument.
        what: &'static str,
        /// Why it is invalid.
        message: String,
    },
    /// The learned estimator (model, metadata or runtime library) cannot be used.
    #[error("estimator {path}: {message}")]
    Estimator {
        /// The model, metadata or library file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A geometric query failed (unsupported shape pair or a numerical failure).
    #[error("geometry query failed for pair {a} / {b}: {message}")]
    Query {
        /// First body.
        a: String,
        /// Second body.
        b: String,
        /// The failure.
        message: String,
    },
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, CoreError>;

/// Checks that `values` has `expected` entries, all finite.
pub fn check_finite(what: &'static str, values: &[f64], expected: usize) -> Result<()> {
    if values.len() != expected {
        return Err(CoreError::Shape {
            what,
            expected,
            got: values.len(),
        });
    }
    if let Some(index) = values.iter().position(|v| !v.is_finite()) {
        return Err(CoreError::NonFinite { what, index });
    }
    Ok(())
}
