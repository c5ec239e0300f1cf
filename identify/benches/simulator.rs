//! Simulator throughput: controller samples per second of the rig's sampled
//! PID (200 Hz, rig quantization), per family. `simulate` runs the periods
//! that hold the mass in a tight loop; `step` steps every period through
//! plant and controller (the cost of a slipping period).
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use identify::controller::*;
use identify::friction::*;
use identify::simulate::*;
use std::hint::black_box;

fn rig_experiment() -> Experiment {
    Experiment::table_4_10()
}

pub fn models() -> Vec<(&'static str, FrictionModel)> {
    vec![
        (
            "coulomb",
            FrictionModel::coulomb(1.744, -1.439, 20.0, 3.0, 0.01).unwrap(),
        ),
        (
            "stiction",
            FrictionModel::stiction(1.744, -1.439, 1.69, -1.39, 20.0, 3.0, 0.01).unwrap(),
        ),
        (
            "exponential",
            FrictionModel::exponential(1.744, -1.439, 0.3, -0.25, 0.05, -0.05, 5.0, 3.0, 0.01)
                .unwrap(),
        ),
    ]
}

fn throughput(c: &mut Criterion) {
    let exp = rig_experiment();
    let duration_s = 240.0;
    let samples = (duration_s * 200.0) as u64;
    let mut g = c.benchmark_group("simulate_sampled_pid_240s");
    g.throughput(Throughput::Elements(samples));
    g.sample_size(20);
    for (name, model) in models() {
        g.bench_with_input(BenchmarkId::from_parameter(name), &model, |b, m| {
            let opts = SimOptions::new(duration_s, Record::EventsOnly).unwrap();
            b.iter(|| black_box(simulate(black_box(m), &exp, &opts)).events.len())
        });
    }
    g.finish();
    let mut g = c.benchmark_group("step_sampled_pid_240s");
    g.throughput(Throughput::Elements(samples));
    g.sample_size(20);
    for (name, model) in models() {
        g.bench_with_input(BenchmarkId::from_parameter(name), &model, |b, m| {
            b.iter(|| {
                let mut sim = Simulator::new(black_box(m), &exp);
                let mut n_events = 0usize;
                for _ in 0..samples {
                    black_box(sim.step(&mut |_| n_events += 1));
                }
                n_events
            })
        });
    }
    g.finish();
}

criterion_group!(benches, throughput);
criterion_main!(benches);
