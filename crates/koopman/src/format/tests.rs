use super::*;
use crate::observables::EncoderInput;
use std::collections::BTreeMap;

/// Deterministic "random" values with all bits busy (not round numbers), so a round trip that
/// loses a bit is caught.
fn values(seed: u64, n: usize) -> Vec<f64> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        })
        .collect()
}

fn mat(seed: u64, r: usize, c: usize) -> DMatrix<f64> {
    DMatrix::from_vec(r, c, values(seed, r * c))
}

fn mlp(seed: u64, widths: &[usize], act: Activation, name: &str) -> Mlp {
    let weights = widths
        .windows(2)
        .enumerate()
        .map(|(l, w)| mat(seed + l as u64, w[1], w[0]))
        .collect();
    let biases = widths[1..]
        .iter()
        .enumerate()
        .map(|(l, &w)| DVector::from_vec(values(seed + 100 + l as u64, w)))
        .collect();
    Mlp::new(weights, biases, act, name).unwrap()
}

fn provenance() -> Provenance {
    BTreeMap::from([
        ("method".to_string(), "test \"quoted\" ünïcode".to_string()),
        ("data".to_string(), "/tmp/x".to_string()),
    ])
}

/// One model of every kind and structure.
pub(crate) fn sample_models() -> Vec<KoopmanModel> {
    let dict = vec![
        Feature::State { index: 0 },
        Feature::State { index: 1 },
        Feature::State { index: 2 },
        Feature::Constant,
        Feature::SinHeading { harmonic: 1 },
        Feature::CosHeading { harmonic: 3 },
        Feature::Monomial {
            exponents: [1, 0, 2],
        },
        Feature::Rbf {
            center: [0.1 + 1e-17, -2.0 / 3.0, std::f64::consts::PI / 7.0],
            width: 0.123_456_789_012_345_68,
        },
    ];
    let l = dict.len();
    let linearized = KoopmanModel {
        kind: ModelKind::Linearized,
        input_map: InputMap::Identity,
        observables: Observables::Dictionary(dict[..4].to_vec()),
        a: mat(1, 4, 4),
        b: mat(2, 4, 2),
        n: Vec::new(),
        c: mat(3, 3, 4),
        decoder: None,
        dt: 0.02,
        provenance: provenance(),
    };
    let edmd = KoopmanModel {
        kind: ModelKind::Edmd,
        input_map: InputMap::SpeedYawRate {
            wheelbase: 0.1 + 0.2,
        },
        observables: Observables::Dictionary(dict.clone()),
        a: mat(4, l, l),
        b: mat(5, l, 2),
        n: Vec::new(),
        c: mat(6, 3, l),
        decoder: None,
        dt: 0.05,
        provenance: Provenance::new(),
    };
    let mut bilinear = edmd.clone();
    bilinear.n = vec![mat(7, l, l), mat(8, l, l)];
    bilinear.dt = 1.0 / 3.0;
    let enc = mlp(9, &[3, 64, 128, 64, 10], Activation::Relu, "encoder");
    let deep = KoopmanModel {
        kind: ModelKind::DeepKoopman,
        input_map: InputMap::Identity,
        observables: Observables::Encoder {
            net: enc,
            input: EncoderInput::FullState,
            input_mean: DVector::from_vec(values(20, 3)),
            input_std: DVector::from_vec(values(21, 3).iter().map(|v| v.abs() + 0.5).collect()),
        },
        a: mat(10, 13, 13),
        b: mat(11, 13, 2),
        n: Vec::new(),
        c: mat(12, 3, 13),
        decoder: Some(mlp(13, &[13, 128, 64, 64, 3], Activation::Tanh, "decoder")),
        dt: 0.02,
        provenance: provenance(),
    };
    let mut deep_bilinear_heading = deep.clone();
    deep_bilinear_heading.observables = Observables::Encoder {
        net: mlp(14, &[2, 16, 5], Activation::Silu, "encoder"),
        input: EncoderInput::Heading,
        input_mean: DVector::zeros(2),
        input_std: DVector::from_element(2, 0.7),
    };
    deep_bilinear_heading.a = mat(15, 8, 8);
    deep_bilinear_heading.b = mat(16, 8, 2);
    deep_bilinear_heading.c = mat(17, 3, 8);
    deep_bilinear_heading.n = vec![mat(18, 8, 8), mat(19, 8, 8)];
    deep_bilinear_heading.decoder = None;
    deep_bilinear_heading.input_map = InputMap::SpeedYawRate { wheelbase: 0.5 };
    for m in [&linearized, &edmd, &bilinear, &deep, &deep_bilinear_heading] {
        m.validate().unwrap();
    }
    vec![linearized, edmd, bilinear, deep, deep_bilinear_heading]
}

fn bits(m: &DMatrix<f64>) -> Vec<u64> {
    m.iter().map(|v| v.to_bits()).collect()
}

#[test]
fn round_trip_is_bit_exact_for_every_kind() {
    for model in sample_models() {
        let bytes = to_bytes(&model);
        let back = from_bytes(&bytes).unwrap();
        // PartialEq on f64 would accept 0.0 == -0.0; compare bits too
        assert_eq!(back, model);
        assert_eq!(bits(&back.a), bits(&model.a));
        assert_eq!(bits(&back.b), bits(&model.b));
        assert_eq!(bits(&back.c), bits(&model.c));
        assert_eq!(back.dt.to_bits(), model.dt.to_bits());
        // and the bytes are canonical
        assert_eq!(to_bytes(&back), bytes);
    }
}

#[test]
fn header_is_aligned_and_data_is_little_endian_row_major() {
    let model = &sample_models()[0];
    let bytes = to_bytes(model);
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    assert_eq!(n % 8, 0);
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let a = &header["a"];
    assert_eq!(a["dtype"], "F64");
    let begin = a["data_offsets"][0].as_u64().unwrap() as usize;
    let first = 8 + n + begin;
    // element (0, 1) is the second value in row-major order
    let v = f64::from_le_bytes(bytes[first + 8..first + 16].try_into().unwrap());
    assert_eq!(v.to_bits(), model.a[(0, 1)].to_bits());
    assert_eq!(header["__metadata__"]["format"], FORMAT_NAME);
}

fn field_of(e: KoopmanError) -> String {
    match e {
        KoopmanError::Format { field, .. } => field,
        KoopmanError::Dimension { what, .. } => what,
        KoopmanError::NonFinite { what } => what,
        KoopmanError::InvalidConfig { field, .. } => field,
    }
}

/// Rewrites the header of a valid file with `edit` and returns the new bytes.
fn edit_header(bytes: &[u8], edit: impl FnOnce(&mut serde_json::Value)) -> Vec<u8> {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    edit(&mut header);
    let json = serde_json::to_vec(&header).unwrap();
    let mut out = (json.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(&json);
    out.extend_from_slice(&bytes[8 + n..]);
    out
}

#[test]
fn bad_files_give_errors_naming_the_field() {
    let models = sample_models();
    let good = to_bytes(&models[2]);
    let case = |bytes: &[u8], field: &str| {
        let e = from_bytes(bytes).unwrap_err();
        let msg = e.to_string();
        assert!(
            field_of(e).contains(field),
            "expected field `{field}` in: {msg}"
        );
    };
    case(&[], "header length");
    case(&good[..5], "header length");
    case(&good[..40], "header length");
    case(&good[..good.len() - 3], "data");
    let mut long = good.clone();
    long.extend_from_slice(&[0; 8]);
    case(&long, "data");
    let mut garbage = good.clone();
    garbage[12] = b'\x01';
    case(&garbage, "header");
    case(&u64::MAX.to_le_bytes(), "header length");
    case(
        &edit_header(&good, |h| h["__metadata__"]["format_version"] = "2".into()),
        "format_version",
    );
    case(
        &edit_header(&good, |h| h["__metadata__"]["format"] = "other".into()),
        "__metadata__.format",
    );
    case(
        &edit_header(&good, |h| {
            h["__metadata__"].as_object_mut().unwrap().remove("dt");
        }),
        "__metadata__.dt",
    );
    case(
        &edit_header(&good, |h| h["__metadata__"]["dt"] = "-1".into()),
        "dt",
    );
    case(
        &edit_header(&good, |h| h["__metadata__"]["lifted_dim"] = "7".into()),
        "lifted_dim",
    );
    case(
        &edit_header(&good, |h| h["__metadata__"]["structure"] = "linear".into()),
        "n0",
    );
    case(
        &edit_header(&good, |h| h["__metadata__"]["kind"] = "magic".into()),
        "kind",
    );
    case(
        &edit_header(&good, |h| {
            h["__metadata__"]["input_map"] = "{\"type\":\"x\"}".into()
        }),
        "input_map",
    );
    case(
        &edit_header(&good, |h| h["a"]["dtype"] = "F32".into()),
        "a.dtype",
    );
    case(
        &edit_header(&good, |h| h["a"]["shape"] = serde_json::json!([8, 4])),
        "a",
    );
    case(
        &edit_header(&good, |h| h["b"]["shape"] = serde_json::json!([16, 1])),
        "b",
    );
    case(
        &edit_header(&good, |h| {
            let o = h.as_object_mut().unwrap();
            let c = o.remove("c").unwrap();
            o.insert("c_renamed".into(), c);
        }),
        "c",
    );
    // a NaN in A
    let mut nan = models[1].clone();
    nan.a[(2, 3)] = f64::NAN;
    case(&to_bytes(&nan), "A");
    let mut inf = models[3].clone();
    if let Some(d) = &mut inf.decoder {
        d.weights[1][(0, 0)] = f64::INFINITY;
    }
    case(&to_bytes(&inf), "decoder.1");
    // wrong layer widths of the encoder
    let deep = to_bytes(&models[3]);
    case(
        &edit_header(&deep, |h| {
            h["__metadata__"]["observables"] =
                r#"{"type":"encoder","input":"full-state","activation":"relu","layers":[3,64,128,64,9]}"#
                    .into()
        }),
        "encoder.3",
    );
}

#[test]
fn structure_names_are_written_once_and_parse_back() {
    for structure in Structure::ALL {
        let name = structure.name();
        assert_eq!(name.parse::<Structure>().unwrap(), structure);
        assert_eq!(structure.to_string(), name);
        // the serde spelling (configs, JSON) is the same name
        assert_eq!(
            serde_json::to_value(structure).unwrap(),
            serde_json::Value::from(name)
        );
    }
    assert_eq!(Structure::expected(), "linear or bilinear");
    match "trilinear".parse::<Structure>().unwrap_err() {
        KoopmanError::InvalidConfig {
            field,
            value,
            allowed,
        } => {
            assert_eq!(field, "structure");
            assert_eq!(value, "`trilinear`");
            assert_eq!(allowed, "linear or bilinear");
        }
        other => panic!("unexpected error {other}"),
    }
    // model files store the same name, and a wrong one is refused naming the field
    let models = sample_models();
    for model in &models {
        let bytes = to_bytes(model);
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
        assert_eq!(
            header["__metadata__"]["structure"],
            model.structure().name()
        );
    }
    let bad = edit_header(&to_bytes(&models[2]), |h| {
        h["__metadata__"]["structure"] = "trilinear".into()
    });
    let e = from_bytes(&bad).unwrap_err();
    assert_eq!(
        e.to_string(),
        "model file field `__metadata__.structure`: `trilinear`, expected linear or bilinear"
    );
}

mod properties {
    use super::*;
    use proptest::prelude::*;

    fn finite() -> impl Strategy<Value = f64> {
        // every finite bit pattern: subnormals, −0.0, extremes
        any::<u64>()
            .prop_map(f64::from_bits)
            .prop_filter("finite", |v| v.is_finite())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Any finite matrices, RBF parameters and dt survive the file bit for bit.
        #[test]
        fn round_trip_of_arbitrary_values(
            l in 1usize..6,
            values in proptest::collection::vec(finite(), 6 * 6 * 4),
            center in proptest::array::uniform3(finite()),
            width in (1e-300f64..1e300),
            dt in (1e-9f64..10.0),
            bilinear in any::<bool>(),
        ) {
            let mut features: Vec<Feature> = vec![Feature::Rbf { center, width }];
            features.extend((0..l - 1).map(|k| Feature::SinHeading { harmonic: k as u32 + 1 }));
            let take = |o: usize, r: usize, c: usize| DMatrix::from_row_slice(r, c, &values[o..o + r * c]);
            let model = KoopmanModel {
                kind: ModelKind::Edmd,
                input_map: InputMap::SpeedYawRate { wheelbase: width },
                observables: Observables::Dictionary(features),
                a: take(0, l, l),
                b: take(36, l, 2),
                n: if bilinear { vec![take(48, l, l), take(84, l, l)] } else { Vec::new() },
                c: take(120, 3, l),
                decoder: None,
                dt,
                provenance: Provenance::new(),
            };
            let bytes = to_bytes(&model);
            let back = from_bytes(&bytes).unwrap();
            prop_assert_eq!(to_bytes(&back), bytes);
            prop_assert_eq!(bits(&back.a), bits(&model.a));
            prop_assert_eq!(back.observables, model.observables);
            prop_assert_eq!(back.dt.to_bits(), dt.to_bits());
        }

        /// Random byte damage never panics the reader.
        #[test]
        fn damaged_files_never_panic(pos in 0usize..4000, byte in any::<u8>(), cut in 0usize..4000) {
            let good = to_bytes(&sample_models()[2]);
            let mut bad = good.clone();
            let p = pos % bad.len();
            bad[p] = byte;
            let _ = from_bytes(&bad);
            let _ = from_bytes(&good[..cut.min(good.len())]);
        }
    }
}
