//! The trace upload's path: bytes → UTF-8 check → table → `Trace` → the
//! simulated-work limit → analysis. Any input may be refused; none may panic.
#![no_main]

use identify::trace::{analyze, AnalysisOptions};
use libfuzzer_sys::fuzz_target;
use stickslip_server::{pipeline, wire};

const RIG: &str = include_str!("../../examples/meta-table-4-10.json");

fuzz_target!(|data: &[u8]| {
    let Ok(text) = wire::csv_text(data) else {
        return;
    };
    let Ok(trace) = pipeline::parse_trace(text, wire::DEFAULT_MAX_TRACE_ROWS) else {
        return;
    };
    let exp = wire::parse_experiment_json(RIG).expect("the example rig parses");
    if pipeline::check_simulated_work(&trace, &exp).is_ok() {
        let _ = analyze(
            &trace,
            &AnalysisOptions::for_quantum(exp.quantization.position_m),
        );
    }
});
