//! The sticking-limits upload's path: bytes → UTF-8 check → table → the
//! static-friction estimate. Any input may be refused; none may panic.
#![no_main]

use identify::static_friction::{estimate, EstimateOptions};
use libfuzzer_sys::fuzz_target;
use stickslip_server::wire;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = wire::csv_text(data) else {
        return;
    };
    if let Ok(rows) = wire::parse_sticking_limits_csv(text) {
        let _ = estimate(&rows, &EstimateOptions::default());
    }
});
