//! The deep-Koopman forward pass against values computed independently with numpy by
//! `tests/golden/make_mlp_golden.py`, from a model file that script wrote with numpy alone.
use koopman::{Activation, KoopmanModel, ModelKind, Structure};
use nalgebra::{DVector, Vector2};
use serde_json::Value;
use sim::{Input, State};

fn golden() -> (KoopmanModel, Value) {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/golden/");
    let bytes = std::fs::read(format!("{dir}deep_model.safetensors")).unwrap();
    let model = koopman::format::from_bytes(&bytes).unwrap();
    let text = std::fs::read_to_string(format!("{dir}deep_model_expected.json")).unwrap();
    (model, serde_json::from_str(&text).unwrap())
}

fn vec(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn close(got: &[f64], want: &[f64], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= 1e-11 * (1.0 + w.abs()),
            "{what}[{i}]: {g} vs numpy {w}"
        );
    }
}

#[test]
fn the_numpy_written_file_has_the_paper_sizes() {
    let (m, _) = golden();
    assert_eq!(m.kind, ModelKind::DeepKoopman);
    assert_eq!(m.structure(), Structure::Linear);
    assert_eq!(m.lifted_dim(), 13);
    let koopman::Observables::Encoder { net, .. } = &m.observables else {
        panic!("not an encoder")
    };
    assert_eq!(net.widths(), vec![3, 64, 128, 64, 10]);
    assert_eq!(
        m.decoder.as_ref().unwrap().widths(),
        vec![13, 128, 64, 64, 3]
    );
    // and it survives a Rust round trip bit for bit
    let again = koopman::format::to_bytes(&m);
    assert_eq!(koopman::format::from_bytes(&again).unwrap(), m);
}

#[test]
fn lift_step_and_decode_match_numpy() {
    let (m, g) = golden();
    let mut ws = m.workspace();
    for (k, case) in g["cases"].as_array().unwrap().iter().enumerate() {
        let x = State::from_column_slice(&vec(&case["x"]));
        let u = Input::from_column_slice(&vec(&case["u"]));
        let mut z = DVector::zeros(13);
        m.lift_into(&x, &mut ws, &mut z);
        close(z.as_slice(), &vec(&case["z"]), &format!("case {k} z"));
        let zn = m.step(&z, &Vector2::new(u[0], u[1]));
        close(
            zn.as_slice(),
            &vec(&case["z_next"]),
            &format!("case {k} z⁺"),
        );
        close(
            m.decode_with(&z, &mut ws).as_slice(),
            &vec(&case["decode_z"]),
            &format!("case {k} decode"),
        );
        close(
            m.output(&z).as_slice(),
            &vec(&case["output_z"]),
            &format!("case {k} C z"),
        );
        close(
            m.decode(&zn).as_slice(),
            &vec(&case["decode_z_next"]),
            &format!("case {k} decode z⁺"),
        );
    }
}

#[test]
fn rollout_matches_numpy() {
    let (m, g) = golden();
    let r = &g["rollout"];
    let x0 = State::from_column_slice(&vec(&r["x0"]));
    let inputs: Vec<Input> = r["inputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|u| Input::from_column_slice(&vec(u)))
        .collect();
    let states = m.rollout(&x0, &inputs);
    let want = r["states"].as_array().unwrap();
    assert_eq!(states.len(), want.len());
    for (k, (s, w)) in states.iter().zip(want).enumerate() {
        close(s.as_slice(), &vec(w), &format!("rollout step {k}"));
    }
}

#[test]
fn activations_match_numpy() {
    let (_, g) = golden();
    let a = &g["activations"];
    let x = vec(&a["x"]);
    for act in [
        Activation::Relu,
        Activation::Tanh,
        Activation::Silu,
        Activation::Softplus,
    ] {
        let got: Vec<f64> = x.iter().map(|v| act.apply(*v)).collect();
        close(&got, &vec(&a[act.name()]), act.name());
    }
}
