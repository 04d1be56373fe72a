//! Criterion bench of the whole pipeline, depth + mask to posture, per mode, voxel edge
//! (0, 1, 2, 3 mm) and size (1k, 3k, 10k, 50k points). One iteration estimates the three
//! benchmark frames of a size (closed, half-open, open; state given), each on its own
//! estimator whose storage is reused, as `scripts/bench.sh`'s comparison does: the reported
//! time is for three frames, the throughput in frames per second.
//!
//! ```sh
//! cargo bench -p mouthpose --bench end_to_end              # about 1 minute
//! cargo bench -p mouthpose --bench end_to_end -- paper/1mm
//! ```

mod support;

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use mouthpose::run;
use mouthpose::skin_ring::DEFAULT_RING;
use mouthpose_kernel::pipeline::{Config, Estimator};
use mouthpose_kernel::voxel::{Anchor, Voxel};
use mouthpose_kernel::{Mode, StatePolicy};

fn end_to_end(c: &mut Criterion) {
    let scenes = support::scenes(&support::SIZES);
    let mut g = c.benchmark_group("e2e");
    for (name, mode) in [("robust", Mode::Robust), ("paper", Mode::Paper)] {
        for &v in &support::VOXELS_MM {
            for &n in &support::SIZES {
                let frames: Vec<_> = scenes.iter().filter(|s| s.target_points == n).collect();
                let mut work: Vec<(Estimator<Vec<Voxel>>, Config)> = frames
                    .iter()
                    .map(|s| {
                        let cfg = Config {
                            voxel_mm: v,
                            anchor: Anchor::World,
                            mode,
                            state: StatePolicy::Given(support::kernel_state(s.state)),
                        };
                        (
                            Estimator::from_storage(run::storage_for(&s.input, None)),
                            cfg,
                        )
                    })
                    .collect();
                // Every frame must give a posture, or the bench would time an error path.
                for (s, (est, cfg)) in frames.iter().zip(work.iter_mut()) {
                    est.begin(cfg)
                        .and_then(|_| run::feed(est, &s.input, Some(DEFAULT_RING)))
                        .and_then(|_| est.finish())
                        .unwrap_or_else(|e| panic!("{} {name} {v} mm: {e}", s.name));
                }
                g.throughput(Throughput::Elements(frames.len() as u64));
                let id = BenchmarkId::new(format!("{name}/{v}mm"), n);
                g.bench_function(id, |b| {
                    b.iter(|| {
                        for (s, (est, cfg)) in frames.iter().zip(work.iter_mut()) {
                            let r = est
                                .begin(cfg)
                                .and_then(|_| run::feed(est, &s.input, Some(DEFAULT_RING)))
                                .and_then(|_| est.finish());
                            black_box(&r);
                        }
                    })
                });
            }
        }
    }
    g.finish();
}

fn config() -> Criterion {
    Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_millis(1000))
        .without_plots()
}

criterion_group! {
    name = benches;
    config = config();
    targets = end_to_end
}
criterion_main!(benches);
