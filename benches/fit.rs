//! Fit time per person on synthetic clouds (3 cameras, σ = 5 mm, 3 % wrong labels, 2 % outliers).
//! `cargo bench --bench fit` (release). The model is the shipped `models/anny/anny.npz`.
//!
//! Two groups: `fit_cpu` measures the benchmark thread's CPU time (Linux schedstat) — the figure
//! that holds on a shared, loaded machine — and `fit_wall` the wall time (which on a 2-core
//! machine shared by several sessions mostly measures the load).

use bodyfuse::body::BodyModel;
use bodyfuse::fit::{self, synth, FitConfig, Optimiser};
use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{Criterion, Throughput};
use std::path::PathBuf;

/// CPU time of the calling thread, ns.
struct ThreadCpuTime;

struct NsFormatter;

impl ValueFormatter for NsFormatter {
    fn scale_values(&self, typical: f64, values: &mut [f64]) -> &'static str {
        let (div, unit) = if typical >= 1e9 {
            (1e9, "s (cpu)")
        } else if typical >= 1e6 {
            (1e6, "ms (cpu)")
        } else if typical >= 1e3 {
            (1e3, "µs (cpu)")
        } else {
            (1.0, "ns (cpu)")
        };
        values.iter_mut().for_each(|v| *v /= div);
        unit
    }
    fn scale_throughputs(&self, _typical: f64, _t: &Throughput, _values: &mut [f64]) -> &'static str {
        "-"
    }
    fn scale_for_machines(&self, _values: &mut [f64]) -> &'static str {
        "ns"
    }
}

impl Measurement for ThreadCpuTime {
    type Intermediate = u64;
    type Value = u64;
    fn start(&self) -> u64 {
        fit::thread_cpu_ns().unwrap_or(0)
    }
    fn end(&self, i: u64) -> u64 {
        fit::thread_cpu_ns().unwrap_or(0).saturating_sub(i)
    }
    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }
    fn zero(&self) -> u64 {
        0
    }
    fn to_f64(&self, v: &u64) -> f64 {
        *v as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        &NsFormatter
    }
}

struct Setup {
    model: BodyModel,
    persons: Vec<synth::SynthPerson>,
}

fn setup() -> Option<Setup> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models/anny/anny.npz");
    let model = match BodyModel::load_npz(&path) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("fit bench: cannot load {}: {e}", path.display());
            return None;
        }
    };
    let joints = fit::body_joint_indices(&model);
    let persons = synth::persons(&model, &joints, &synth::SynthConfig::default(), 8, 1);
    Some(Setup { model, persons })
}

fn per_person<M: Measurement>(c: &mut Criterion<M>, group: &str, s: &Setup) {
    let mut g = c.benchmark_group(group);
    g.sample_size(15);
    let configs = [
        ("fit_person_lm", FitConfig::default(), false),
        (
            "fit_person_adam_200it",
            FitConfig {
                optimiser: bodyfuse::fit::OptimiserConfig {
                    kind: Optimiser::Adam,
                    inner_iterations: 10,
                    outer_iterations: 20,
                    ..Default::default()
                },
                ..Default::default()
            },
            false,
        ),
        (
            "fit_person_centroid_only",
            FitConfig {
                research: bodyfuse::fit::ResearchConfig {
                    ablation: fit::Ablation::CentroidOnly,
                    ..Default::default()
                },
                ..Default::default()
            },
            false,
        ),
        ("fit_person_warm_start", FitConfig::default(), true),
    ];
    for (name, cfg, warm) in configs {
        // As the product runs it: with the pose prior learned from the simulator's sampler.
        let fitter = bodyfuse::fit::production_fitter(&s.model, &cfg).unwrap_or_else(|e| panic!("{e}")).0;
        let mut k = 0;
        g.bench_function(name, |b| {
            b.iter(|| {
                let sp = &s.persons[k % s.persons.len()];
                k += 1;
                fitter
                    .fit(&sp.points, if warm { Some(&sp.gt_params) } else { None }, &[], 0)
                    .map(|r| r.report.iterations)
                    .unwrap_or(0)
            })
        });
    }
    g.finish();
}

fn main() {
    let Some(s) = setup() else { return };
    let mut cpu = Criterion::default().with_measurement(ThreadCpuTime).configure_from_args();
    per_person(&mut cpu, "fit_cpu", &s);
    let mut wall: Criterion<WallTime> = Criterion::default().configure_from_args();
    per_person(&mut wall, "fit_wall", &s);
    let inputs: Vec<fit::PersonInput> = s
        .persons
        .iter()
        .take(2)
        .enumerate()
        .map(|(i, p)| fit::PersonInput {
            person: i as u16,
            points: p.points.clone(),
            warm_start: None,
        })
        .collect();
    let mut g = wall.benchmark_group("fit_wall");
    g.sample_size(10);
    // The fitter is built once per job in `run`/`eval`; a frame costs the fits alone.
    let fitter = bodyfuse::fit::production_fitter(&s.model, &FitConfig::default())
        .unwrap_or_else(|e| panic!("{e}"))
        .0;
    g.bench_function("fit_frame_2_persons", |b| {
        b.iter(|| fit::fit_frame_with(&fitter, &inputs).persons.len())
    });
    g.finish();
    wall.final_summary();
    cpu.final_summary();
}
