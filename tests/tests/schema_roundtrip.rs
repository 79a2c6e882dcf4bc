//! Every schema message survives JSON encoding bit-exactly (arrays keep NaN payloads, −0.0 and
//! subnormals; scalars keep NaN/±∞), its JSON Schema describes arrays as base64 strings, and a
//! bad message is refused with an error naming the message and the field (DESIGN §3).

#[path = "record_common/mod.rs"]
mod common;

use coupler::schema::{
    Channel, F64Array, Hello, Message, SCHEMA_VERSION, Side, U32Array, U64Array, check_compatible,
    decode,
};
use coupler::{CouplerError, schema};

fn roundtrip(m: &Message) -> Message {
    let json = m.to_json().expect("encodes");
    Message::decode_json(m.channel(), &json).expect("decodes")
}

/// Bitwise equality of f64 slices (NaN == NaN with the same payload, −0.0 ≠ 0.0).
fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn every_message_round_trips() {
    let hello = Message::Hello(Hello {
        schema_version: SCHEMA_VERSION.to_string(),
        side: Side::Fluid,
        backend: "cosim-fluid".into(),
        backend_version: "0.1.0".into(),
    });
    let mut all = vec![hello, Message::Fault(common::fault(3))];
    all.extend(common::step_messages(3, 50, 7, true));
    let mut seen = std::collections::BTreeSet::new();
    for m in &all {
        assert_eq!(&roundtrip(m), m, "{} does not round-trip", m.channel());
        seen.insert(m.channel());
    }
    assert_eq!(seen.len(), Channel::ALL.len(), "the test covers every channel");
}

/// The plain serde_json bytes of a message, to hold the spliced encoding against.
fn serde_json_bytes(m: &Message) -> Vec<u8> {
    let r = match m {
        Message::Hello(x) => serde_json::to_vec(x),
        Message::Step(x) => serde_json::to_vec(x),
        Message::Kinematics(x) => serde_json::to_vec(x),
        Message::Occupancy(x) => serde_json::to_vec(x),
        Message::DemDiagnostics(x) => serde_json::to_vec(x),
        Message::Loads(x) => serde_json::to_vec(x),
        Message::FluidDiagnostics(x) => serde_json::to_vec(x),
        Message::Fault(x) => serde_json::to_vec(x),
        Message::VizParticles(x) => serde_json::to_vec(x),
        Message::VizGrid(x) => serde_json::to_vec(x),
    };
    r.expect("serde_json encodes")
}

/// `Message::encode_json` splices the base64 of the bulk arrays into the JSON instead of
/// letting serde_json copy and escape-scan it; its bytes must be exactly serde_json's, for every
/// channel, for arrays of every length modulo 3 (base64 padding), empty arrays, and text that
/// holds quotes, `""` and escapes next to the placeholders.
#[test]
fn spliced_encoding_is_serde_json_byte_for_byte() {
    let mut all = vec![Message::Fault(common::fault(3))];
    all.extend(common::step_messages(3, 50, 7, true));
    for n in 0..4 {
        let mut k = common::kinematics(9, n);
        // 8·len bytes of f64: lengths 0, 1, 2 give 0, 2 and 1 modulo 3.
        k.positions_m = F64Array((0..n).map(|i| i as f64 * 0.25).collect());
        k.ids = U32Array((0..n as u32).collect());
        all.push(Message::Kinematics(k));
    }
    let mut f = common::fault(4);
    f.detail = "a \"quoted\" cause, an empty \"\" string, a \\ and a\nnewline, bin:0:8".into();
    f.field = Some(String::new());
    all.push(Message::Fault(f));
    let mut out = Vec::new();
    for m in &all {
        let expected = serde_json_bytes(m);
        assert_eq!(
            String::from_utf8_lossy(&m.to_json().expect("encodes")),
            String::from_utf8_lossy(&expected),
            "{}",
            m.channel()
        );
        // Appending to a non-empty buffer keeps what was there (the flight recorder's use).
        out.clear();
        out.extend_from_slice(b"prefix");
        m.encode_json(&mut out).expect("encodes");
        assert_eq!(&out[..6], b"prefix");
        assert_eq!(&out[6..], &expected[..], "{} appended", m.channel());
    }
}

#[test]
fn arrays_are_bit_exact() {
    let specials = vec![
        f64::from_bits(0x7ff8_0000_0000_0001), // quiet NaN with a payload
        f64::from_bits(0xfff4_0000_0000_dead), // signalling NaN, sign bit set
        -0.0,
        0.0,
        f64::from_bits(1),                     // smallest subnormal
        f64::from_bits(0x000f_ffff_ffff_ffff), // largest subnormal
        f64::MIN_POSITIVE,
        f64::MAX,
        f64::MIN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        std::f64::consts::PI,
        1.0 / 3.0,
    ];
    let mut k = common::kinematics(0, 5);
    k.positions_m = F64Array(specials.clone());
    let back = match roundtrip(&Message::Kinematics(k)) {
        Message::Kinematics(k) => k,
        other => panic!("wrong variant {other:?}"),
    };
    assert_eq!(bits(&back.positions_m), bits(&specials));

    let ids = vec![0, 1, u32::MAX, 0x8000_0000];
    let json = serde_json::to_string(&U32Array(ids.clone())).expect("encodes");
    let back: U32Array = serde_json::from_str(&json).expect("decodes");
    assert_eq!(back.0, ids);
    let big = vec![0, u64::MAX, 1 << 63];
    let json = serde_json::to_string(&U64Array(big.clone())).expect("encodes");
    let back: U64Array = serde_json::from_str(&json).expect("decodes");
    assert_eq!(back.0, big);
    // Little-endian on the wire: 1.0f64 is 00 00 00 00 00 00 f0 3f.
    assert_eq!(serde_json::to_string(&F64Array(vec![1.0])).expect("encodes"), "\"AAAAAAAA8D8=\"");
    assert_eq!(serde_json::to_string(&F64Array(vec![])).expect("encodes"), "\"\"");
}

#[test]
fn scalar_non_finite_values_survive() {
    let mut d = common::fluid_diag(1);
    d.cfl = f64::NAN;
    d.ke_j = f64::INFINITY;
    d.max_div_1_s = f64::NEG_INFINITY;
    let json = Message::FluidDiagnostics(d.clone()).to_json().expect("encodes");
    let text = String::from_utf8(json.clone()).expect("utf8");
    assert!(text.contains("\"cfl\":\"NaN\""), "{text}");
    let back: coupler::schema::FluidDiagnostics =
        decode(Channel::FluidDiagnostics, &json).expect("decodes");
    assert!(back.cfl.is_nan());
    assert_eq!(back.ke_j, f64::INFINITY);
    assert_eq!(back.max_div_1_s, f64::NEG_INFINITY);
    let mut f = common::fault(2);
    f.value = Some(f64::NAN);
    let back = roundtrip(&Message::Fault(f));
    match back {
        Message::Fault(f) => assert!(f.value.is_some_and(f64::is_nan)),
        other => panic!("wrong variant {other:?}"),
    }
}

fn decode_err(channel: Channel, json: &str) -> (String, String, String) {
    match Message::decode_json(channel, json.as_bytes()) {
        Err(CouplerError::Decode { message, field, detail }) => (message, field, detail),
        other => panic!("expected a decode error, got {other:?}"),
    }
}

#[test]
fn decode_errors_name_message_and_field() {
    let good = String::from_utf8(
        Message::Occupancy(common::occupancy(0, 3, 2)).to_json().expect("encodes"),
    )
    .expect("utf8");
    // Corrupt the base64 of centre.fraction.
    let mut v: serde_json::Value = serde_json::from_str(&good).expect("json");
    v["centre"]["fraction"] = serde_json::Value::String("not base64!".into());
    let (message, field, detail) = decode_err(Channel::Occupancy, &v.to_string());
    assert_eq!(message, "cosim.Occupancy");
    assert_eq!(field, "centre.fraction");
    assert!(detail.contains("base64"), "{detail}");
    // 12 bytes is not a whole number of f64.
    v["centre"]["fraction"] = serde_json::Value::String("AAAAAAAAAAAAAAAA".into());
    let (_, field, detail) = decode_err(Channel::Occupancy, &v.to_string());
    assert_eq!(field, "centre.fraction");
    assert!(detail.contains("whole number of f64"), "{detail}");
    // Missing field.
    let (message, field, detail) = decode_err(Channel::Step, r#"{"step":1,"t_s":0.0,"n_sub":3}"#);
    assert_eq!(message, "cosim.StepControl");
    assert!(detail.contains("dt_s"), "{field}: {detail}");
    // Wrong type.
    let (_, field, _) =
        decode_err(Channel::Step, r#"{"step":"one","t_s":0.0,"dt_s":1e-3,"n_sub":3}"#);
    assert_eq!(field, "step");
    // Unknown field (a typo must not pass silently).
    let (_, _, detail) =
        decode_err(Channel::Step, r#"{"step":1,"t_s":0.0,"dt_s":1e-3,"n_sub":3,"dt":1}"#);
    assert!(detail.contains("dt"), "{detail}");
    // Trailing garbage.
    let (_, field, _) =
        decode_err(Channel::Step, r#"{"step":1,"t_s":0.0,"dt_s":1e-3,"n_sub":3} x"#);
    assert_eq!(field, "(end)");
    // The Display form carries all three.
    let e = Message::decode_json(Channel::Loads, b"{\"step\":1}").expect_err("incomplete");
    let text = e.to_string();
    assert!(text.contains("cosim.HydroLoads") && text.contains("ids"), "{text}");
}

#[test]
fn json_schemas_describe_the_wire() {
    for c in Channel::ALL {
        let s = serde_json::to_value(c.json_schema()).expect("schema is JSON");
        assert_eq!(s["title"], c.schema_name(), "{c}");
        assert!(s.get("$defs").is_none() && s.get("definitions").is_none(), "{c}: inlined");
        assert!(!s.to_string().contains("$ref"), "{c}: no $ref (Foxglove cannot follow them)");
    }
    let k = serde_json::to_value(Channel::Kinematics.json_schema()).expect("schema is JSON");
    let pos = &k["properties"]["positions_m"];
    assert_eq!(pos["type"], "string");
    assert_eq!(pos["contentEncoding"], "base64");
    assert!(
        pos["description"]
            .as_str()
            .is_some_and(|d| d.contains("little-endian") && d.contains("f64"))
    );
    let ids = &k["properties"]["ids"];
    assert!(ids["description"].as_str().is_some_and(|d| d.contains("u32")));
    let g = serde_json::to_value(Channel::VizGrid.json_schema()).expect("schema is JSON");
    assert_eq!(g["properties"]["data"]["contentEncoding"], "base64");
    assert_eq!(Channel::VizParticles.schema_name(), "foxglove.SceneUpdate");
    assert_eq!(Channel::VizGrid.schema_name(), "foxglove.Grid");
    for c in Channel::ALL {
        assert_eq!(Channel::from_topic(c.topic()), Some(c));
    }
    let all = schema::all_json_schemas();
    assert_eq!(all["schema_version"], SCHEMA_VERSION);
    assert_eq!(all["schemas"].as_object().map(|m| m.len()), Some(Channel::ALL.len()));
    assert_eq!(all["schemas"]["cosim.StepControl"]["additionalProperties"], false);
}

#[test]
fn schema_version_handshake() {
    assert!(check_compatible(Side::Dem, SCHEMA_VERSION).is_ok());
    let e = check_compatible(Side::Dem, "9.0.0").expect_err("major differs");
    assert!(e.to_string().contains("dem side") && e.to_string().contains("9.0.0"), "{e}");
    assert!(check_compatible(Side::Fluid, "banana").is_err());
    // semver: the version constant parses.
    let parts: Vec<u64> = SCHEMA_VERSION.split('.').map(|p| p.parse().expect("number")).collect();
    assert_eq!(parts.len(), 3);
    let _ = schema::MESSAGE_ENCODING;
}
