//! Fit time per person on synthetic clouds (3 cameras, σ = 5 mm, 3 % wrong labels, 2 % outliers).
//! `cargo bench --bench fit` (release). The model is the shipped `models/anny/anny.npz`.

use bodyfuse::body::BodyModel;
use bodyfuse::fit::{self, synth, FitConfig, Optimiser};
use criterion::{criterion_group, criterion_main, Criterion};
use std::path::PathBuf;

fn bench(c: &mut Criterion) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models/anny/anny.npz");
    let model = match BodyModel::load_npz(&path) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("fit bench: cannot load {}: {e}", path.display());
            return;
        }
    };
    let joints = fit::body_joint_indices(&model);
    let persons = synth::persons(&model, &joints, &synth::SynthConfig::default(), 8, 1);
    let mut g = c.benchmark_group("fit");
    g.sample_size(20);
    for (name, cfg) in [
        ("fit_person_lm", FitConfig::default()),
        ("fit_person_adam", FitConfig { optimiser: Optimiser::Adam, inner_iterations: 10, outer_iterations: 10, ..Default::default() }),
        ("fit_person_centroid_only", FitConfig { ablation: fit::Ablation::CentroidOnly, ..Default::default() }),
    ] {
        let fitter = fit::Fitter::new(&model, cfg).unwrap_or_else(|e| panic!("{e}"));
        let mut k = 0;
        g.bench_function(name, |b| {
            b.iter(|| {
                let sp = &persons[k % persons.len()];
                k += 1;
                fitter.fit(&sp.points, None, &[], 0).map(|r| r.report.iterations).unwrap_or(0)
            })
        });
    }
    let warm = fit::Fitter::new(&model, FitConfig::default()).unwrap_or_else(|e| panic!("{e}"));
    let mut k = 0;
    g.bench_function("fit_person_warm_start", |b| {
        b.iter(|| {
            let sp = &persons[k % persons.len()];
            k += 1;
            warm.fit(&sp.points, Some(&sp.gt_params), &[], 0).map(|r| r.report.iterations).unwrap_or(0)
        })
    });
    let inputs: Vec<fit::PersonInput> =
        persons.iter().take(2).enumerate().map(|(i, p)| fit::PersonInput { person: i as u16, points: p.points.clone(), warm_start: None }).collect();
    g.bench_function("fit_frame_2_persons", |b| b.iter(|| fit::fit_frame(&model, &inputs, &FitConfig::default()).map(|f| f.persons.len()).unwrap_or(0)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
