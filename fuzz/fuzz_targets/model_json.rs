//! Friction model JSON → `FrictionModel`; a model that parses writes back
//! to a document that parses to the same model.
#![no_main]

use libfuzzer_sys::fuzz_target;
use stickslip_server::wire;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(model) = wire::parse_model_json(text) {
        let back = wire::model_to_json(&model).to_string();
        let again = wire::parse_model_json(&back).expect("a written model parses");
        assert_eq!(again, model, "{back}");
    }
});
