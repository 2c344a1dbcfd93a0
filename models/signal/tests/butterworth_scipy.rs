//! Butterworth filters against scipy.signal: `butter(..., output='sos')` then `sosfilt` and
//! `sosfiltfilt`, on the vectors `tests/data/butterworth_reference.py` wrote (scipy's version is
//! recorded in the JSON). Every sample must agree to 1e-9.
use exo_signal::butterworth::{BandType, butter};
use serde_json::Value;

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn causal_and_zero_phase_outputs_match_scipy_to_1e_9() {
    let text = include_str!("data/butterworth_reference.json");
    let data: Value = serde_json::from_str(text).unwrap();
    let cases = data["cases"].as_array().unwrap();
    assert!(cases.len() >= 10);
    for c in cases {
        let order = c["order"].as_u64().unwrap() as usize;
        let band = match c["kind"].as_str().unwrap() {
            "lowpass" => BandType::Lowpass,
            "highpass" => BandType::Highpass,
            "bandpass" => BandType::Bandpass,
            "bandstop" => BandType::Bandstop,
            k => panic!("unknown kind {k}"),
        };
        let cutoff = floats(&c["cutoff_hz"]);
        let fs = c["fs_hz"].as_f64().unwrap();
        let sos = butter(order, band, &cutoff, fs).unwrap();
        assert_eq!(
            sos.sections.len() as u64,
            c["sections"].as_u64().unwrap(),
            "{c:?}"
        );
        let x = floats(&c["input"]);
        let label = format!("order {order} {band:?} {cutoff:?} at {fs} Hz");
        for (ours, theirs, what) in [
            (sos.filter(&x), floats(&c["sosfilt"]), "sosfilt"),
            (
                sos.filtfilt(&x).unwrap(),
                floats(&c["sosfiltfilt"]),
                "sosfiltfilt",
            ),
        ] {
            assert_eq!(ours.len(), theirs.len());
            let worst = ours
                .iter()
                .zip(&theirs)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(
                worst < 1e-9,
                "{label} {what}: max |ours - scipy| = {worst:e}"
            );
        }
    }
}
