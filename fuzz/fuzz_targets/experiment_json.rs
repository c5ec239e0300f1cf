//! Experiment metadata JSON (docs/formats.md) → the validated `Experiment`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use stickslip_server::wire;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = wire::parse_experiment_json(text);
    }
});
