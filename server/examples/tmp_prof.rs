use std::time::Instant;
fn main() {
    let sl = std::fs::read_to_string("examples/table-3-1.csv").unwrap();
    let tr = std::fs::read_to_string("examples/trace-rig-8hz.csv").unwrap();
    let meta = std::fs::read_to_string("examples/meta-rig.json").unwrap();
    let t = Instant::now();
    for _ in 0..200 {
        stickslip_server::http::sticking_limits::derive_estimate(&sl).unwrap();
    }
    println!("estimate: {:?}/call", t.elapsed() / 200);
    let t = Instant::now();
    for _ in 0..200 {
        stickslip_server::pipeline::analyze_trace(&tr, &meta, 1_000_000).unwrap();
    }
    println!("analyze_trace: {:?}/call", t.elapsed() / 200);
    let t = Instant::now();
    for _ in 0..200 {
        stickslip_server::wire::parse_trace_csv(&tr).unwrap();
    }
    println!("parse trace: {:?}/call", t.elapsed() / 200);
}
