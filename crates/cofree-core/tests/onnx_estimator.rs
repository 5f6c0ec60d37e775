//! The learned estimator on the shipped model (`models/risk_estimator.onnx`) with the ONNX
//! Runtime library of the `onnxruntime` wheel: loads, reproduces export-time outputs, refuses
//! corrupt or mismatched files at load, and drives the control step deterministically.
//!
//! The runtime is found through `ORT_DYLIB_PATH`, else in the repository's `.venv` (what
//! `scripts/setup.sh` installs). These tests fail, not skip, when neither exists.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers outside #[test] functions
#![cfg(feature = "onnx")]

use std::path::{Path, PathBuf};

use cofree_core::CoreError;
use cofree_core::pipeline::{Chunk, Pipeline, PipelineConfig, StepInput, Variant, scenario};
use cofree_core::risk::{
    CandidateGeometry, OnnxRisk, OnnxRiskOptions, RiskBatch, RiskEstimate, RiskEstimator,
};
use cofree_core::robot::Robot;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn model_path() -> PathBuf {
    root().join("models/risk_estimator.onnx")
}

/// `ORT_DYLIB_PATH`, else the checkout's `.venv` (`cofree_core::risk::venv_runtime`).
fn runtime() -> PathBuf {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        return PathBuf::from(p);
    }
    cofree_core::risk::venv_runtime(&root().join(".venv")).unwrap_or_else(|| {
        panic!("no ONNX Runtime library: set ORT_DYLIB_PATH or run scripts/setup.sh (installs onnxruntime into .venv)")
    })
}

fn options() -> OnnxRiskOptions {
    OnnxRiskOptions {
        runtime: Some(runtime()),
        ..OnnxRiskOptions::new(model_path())
    }
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cofree-onnx-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn estimator_error(r: Result<OnnxRisk, CoreError>) -> String {
    match r {
        Err(e) => e.to_string(),
        Ok(_) => panic!("expected the load to fail"),
    }
}

#[test]
fn shipped_model_loads_and_passes_its_self_test() {
    let m = OnnxRisk::load(&options()).unwrap();
    let meta = m.metadata();
    assert_eq!(meta.horizon, 16);
    assert_eq!(meta.dims.obs, meta.z_dim + 16);
    assert!(meta.tau_down <= meta.tau_up);
    assert!(m.name().starts_with("onnx:"));
    assert!(!m.needs_geometry());
}

#[test]
fn corrupt_model_is_refused_at_load() {
    let d = tmp("corrupt");
    let mut bytes = std::fs::read(model_path()).unwrap();
    let n = bytes.len();
    bytes[n / 2] ^= 0xff;
    std::fs::write(d.join("m.onnx"), &bytes).unwrap();
    std::fs::copy(model_path().with_extension("json"), d.join("m.json")).unwrap();
    let e = estimator_error(OnnxRisk::load(&OnnxRiskOptions {
        model: d.join("m.onnx"),
        ..options()
    }));
    assert!(e.contains("does not match its metadata"), "{e}");

    // a truncated file whose metadata was updated to match: ONNX Runtime refuses it
    let cut = &bytes[..n / 3];
    std::fs::write(d.join("t.onnx"), cut).unwrap();
    let mut meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(model_path().with_extension("json")).unwrap(),
    )
    .unwrap();
    use sha2::Digest;
    let sha: String = sha2::Sha256::digest(cut)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    meta["model_sha256"] = sha.into();
    std::fs::write(d.join("t.json"), serde_json::to_string(&meta).unwrap()).unwrap();
    let e = estimator_error(OnnxRisk::load(&OnnxRiskOptions {
        model: d.join("t.onnx"),
        ..options()
    }));
    assert!(e.contains("cannot load the model"), "{e}");
}

fn with_metadata(name: &str, edit: impl FnOnce(&mut serde_json::Value)) -> OnnxRiskOptions {
    let d = tmp(name);
    std::fs::copy(model_path(), d.join("m.onnx")).unwrap();
    let mut meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(model_path().with_extension("json")).unwrap(),
    )
    .unwrap();
    edit(&mut meta);
    std::fs::write(d.join("m.json"), serde_json::to_string(&meta).unwrap()).unwrap();
    OnnxRiskOptions {
        model: d.join("m.onnx"),
        ..options()
    }
}

#[test]
fn mismatched_metadata_is_refused_at_load() {
    let e = estimator_error(OnnxRisk::load(&with_metadata("horizon", |m| {
        m["horizon"] = 8.into();
        m["dims"]["horizon"] = 8.into();
    })));
    assert!(e.contains("input `actions`"), "{e}");
    let e = estimator_error(OnnxRisk::load(&with_metadata("zdim", |m| {
        m["z_dim"] = 32.into()
    })));
    assert!(e.contains("z_dim"), "{e}");
    let e = estimator_error(OnnxRisk::load(&with_metadata("selftest", |m| {
        let r = m["self_test"]["risk"][0].as_f64().unwrap();
        m["self_test"]["risk"][0] = (r + 0.01).into();
    })));
    assert!(e.contains("self-test failed"), "{e}");
    let e = estimator_error(OnnxRisk::load(&with_metadata("thresholds", |m| {
        m["tau_down"] = 2.0.into()
    })));
    assert!(e.contains("tau_down"), "{e}");
    let e = estimator_error(OnnxRisk::load(&with_metadata("garbage", |m| {
        *m = serde_json::json!({"x": 1})
    })));
    assert!(e.contains("invalid estimator metadata"), "{e}");
}

#[test]
fn missing_files_are_clear_errors() {
    let e = estimator_error(OnnxRisk::load(&OnnxRiskOptions {
        model: "/nonexistent/m.onnx".into(),
        ..options()
    }));
    assert!(e.contains("/nonexistent/m.onnx"), "{e}");
    let e = estimator_error(OnnxRisk::load(&OnnxRiskOptions {
        runtime: Some("/nonexistent/libort.so".into()),
        ..options()
    }));
    assert!(e.contains("/nonexistent/libort.so"), "{e}");
}

fn start() -> Vec<f64> {
    scenario::reach_pose()
}

/// Converging chunk (tools move towards each other at `speed` m/s along y).
fn converging(seq: u64, stamp: f64, speed: f64, z: &[f32]) -> Chunk {
    scenario::converging_chunk(seq, stamp, speed, z.to_vec())
}

#[test]
fn estimates_follow_the_batch_and_the_geometry_floor() {
    let mut m = OnnxRisk::load(&options()).unwrap();
    let robot = Robot::piper_dual().unwrap();
    let q = start();
    let ee = robot.ee_poses(&q);
    let z = vec![0.1f32; m.metadata().z_dim];
    let a = converging(1, 0.0, 0.2, &z).actions;
    let actions: Vec<f64> = [a.clone(), a.clone(), a].concat();
    let clear = CandidateGeometry {
        feasible: true,
        contact: false,
        d_min: 0.1,
        ttc: 0.533,
    };
    let geometry = [
        clear,
        CandidateGeometry {
            feasible: false,
            ..clear
        },
        CandidateGeometry {
            contact: true,
            ..clear
        },
    ];
    let batch = RiskBatch {
        q: &q,
        ee: &ee,
        grippers: &[0.02, 0.02],
        z: &z,
        horizon: 16,
        actions: &actions,
        geometry: &geometry,
        dt: 1.0 / 30.0,
    };
    let mut out = [RiskEstimate::default(); 3];
    m.estimate(&batch, &mut out).unwrap();
    assert!((0.0..=1.0).contains(&out[0].risk) && out[0].d_min_mm >= 0.0 && out[0].ttc_s >= 0.0);
    assert_eq!(out[1].risk, 1.0, "infeasible -> 1");
    assert_eq!(out[2].risk, 1.0, "contact -> 1");
    assert_eq!(
        out[1].d_min_mm, out[0].d_min_mm,
        "same inputs, same regression outputs"
    );
    // the wrong z width is an error, not a silent result
    let bad = RiskBatch {
        z: &z[1..],
        ..batch
    };
    assert!(m.estimate(&bad, &mut out).is_err());
}

#[test]
fn control_step_with_the_learned_estimator_is_deterministic() {
    let run = || {
        let est = OnnxRisk::load(&options()).unwrap();
        let z = vec![0.0f32; est.metadata().z_dim];
        let robot = Robot::piper_dual().unwrap();
        let cfg = PipelineConfig::variant(Variant::Full);
        let mut p = Pipeline::new(robot, cfg, Box::new(est)).unwrap();
        let mut q = start();
        let mut outs = Vec::new();
        for k in 0..40 {
            let t = k as f64 / 30.0;
            let chunk = (k % 3 == 0).then(|| converging(k as u64 + 1, t, 0.25, &z));
            let out = p.step(&StepInput {
                t,
                q: q.clone(),
                chunk,
                objects: [None, None],
                hold: None,
                contact: None,
                joined: false,
            });
            if let Some(c) = &out.command {
                q = c.clone();
            }
            outs.push(out);
        }
        outs
    };
    let (a, b) = (run(), run());
    assert_eq!(a, b);
    assert!(a.iter().all(|o| {
        o.decision
            .candidates
            .iter()
            .all(|c| (0.0..=1.0).contains(&c.risk))
    }));
    assert!(
        a.iter().any(|o| o.command.is_some()),
        "the arms moved at some point"
    );
}
