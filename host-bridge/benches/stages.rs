//! Criterion benches of the kernel's stages at 1k, 3k, 10k and 50k points (the half-open
//! benchmark scene of each size, `support`): deprojection, voxel grid (insert + finalize) at
//! 0, 1, 2 and 3 mm, the model fits (on the whole cloud, as the paper mode fits, and on a
//! 64-point contour, as the robust mode fits), everything after the grid (`finish`, which
//! holds the robust mode's contour tracing) and the pose.
//!
//! ```sh
//! cargo bench -p mouthpose --bench stages              # about 2 minutes
//! cargo bench -p mouthpose --bench stages -- --quick   # shorter
//! cargo bench -p mouthpose --bench stages -- fit/      # one group
//! ```
//!
//! Contour tracing (`robust::contour::trace`) is not public, so it has no bench of its own:
//! `finish/robust` is the robust path's public entry that includes it (with the gate, RANSAC
//! plane, occluder split, lip surface and contour fits).

mod support;

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BatchSize, BenchmarkId, Criterion, Throughput};
use mouthpose::run;
use mouthpose::skin_ring::DEFAULT_RING;
use mouthpose::synth::MouthState;
use mouthpose_kernel::camera;
use mouthpose_kernel::fit::{circle, ellipse, plane, quadric};
use mouthpose_kernel::geom::Frame;
use mouthpose_kernel::pipeline::{Config, Estimator};
use mouthpose_kernel::pose::{three_point_normal, Pose};
use mouthpose_kernel::voxel::{Anchor, Voxel, VoxelGrid};
use mouthpose_kernel::{Mode, StatePolicy};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use support::BenchScene;

/// Geometric refinements: the robust mode's iteration cap.
const REFINE_MAX_ITER: u32 = 25;

fn scenes() -> Vec<BenchScene> {
    support::SIZES
        .iter()
        .map(|&n| support::make(MouthState::HalfOpen, n).unwrap_or_else(|e| panic!("scene: {e:#}")))
        .collect()
}

fn deproject(c: &mut Criterion, scenes: &[BenchScene]) {
    let mut g = c.benchmark_group("deproject");
    for s in scenes {
        let k = s.intrinsics();
        let (depth, mask) = s.frame();
        let w = depth.width as usize;
        g.throughput(Throughput::Elements(s.points as u64));
        // Every image row, as `push_depth_row` gets them (`mouthpose fit`): every pixel is
        // looked at.
        g.bench_with_input(BenchmarkId::new("rows", s.points), s, |b, _| {
            b.iter(|| {
                let mut acc = [0.0f32; 3];
                for v in 0..depth.height as usize {
                    let r = v * w..(v + 1) * w;
                    let _ = camera::deproject_row(
                        &k,
                        v as u16,
                        &depth.data[r.clone()],
                        &mask.data[r],
                        |p| {
                            acc[0] += p[0];
                            acc[1] += p[1];
                            acc[2] += p[2];
                        },
                    );
                }
                black_box(acc)
            })
        });
        // The runs of masked pixels, found 16 mask bytes at a time, through `deproject_run`:
        // what `mouthpose fit` feeds the kernel (`run::feed`) instead of whole rows.
        g.bench_with_input(BenchmarkId::new("masked_runs", s.points), s, |b, _| {
            b.iter(|| {
                let mut acc = [0.0f32; 3];
                run::masked_runs(&mask.data, w, |v, u0, u1| {
                    let d = &depth.data[v * w + u0..v * w + u1];
                    let _ = camera::deproject_run(&k, v as u16, u0 as u16, d, |p| {
                        acc[0] += p[0];
                        acc[1] += p[1];
                        acc[2] += p[2];
                    });
                });
                black_box(acc)
            })
        });
        // The same runs found beforehand: deprojection alone, the per-point cost.
        let mut runs: Vec<(u16, u16, &[u16])> = Vec::new();
        run::masked_runs(&mask.data, w, |v, u0, u1| {
            runs.push((v as u16, u0 as u16, &depth.data[v * w + u0..v * w + u1]));
        });
        g.bench_with_input(BenchmarkId::new("points_only", s.points), s, |b, _| {
            b.iter(|| {
                let mut acc = [0.0f32; 3];
                for &(row, u0, d) in &runs {
                    let _ = camera::deproject_run(&k, row, u0, d, |p| {
                        acc[0] += p[0];
                        acc[1] += p[1];
                        acc[2] += p[2];
                    });
                }
                black_box(acc)
            })
        });
    }
    g.finish();
}

fn voxel(c: &mut Criterion, scenes: &[BenchScene]) {
    let mut g = c.benchmark_group("voxel");
    for s in scenes {
        let cloud = s.cloud_mm();
        g.throughput(Throughput::Elements(cloud.len() as u64));
        for &v in &support::VOXELS_MM {
            // The storage `mouthpose fit` gives a frame: twice the points.
            let mut grid = VoxelGrid::from_storage(vec![Voxel::EMPTY; (2 * cloud.len()).max(1024)]);
            g.bench_with_input(
                BenchmarkId::new(format!("{v}mm"), s.points),
                &cloud,
                |b, cloud| {
                    b.iter(|| {
                        grid.reset(v, Anchor::World).expect("valid voxel size");
                        for p in cloud {
                            grid.push(*p);
                        }
                        black_box(grid.finalize().len())
                    })
                },
            );
        }
    }
    g.finish();
}

fn fits(c: &mut Criterion, scenes: &[BenchScene]) {
    let mut g = c.benchmark_group("fit");
    for s in scenes {
        let cloud = s.cloud_mm();
        let n = cloud.len();
        let xy: Vec<[f32; 2]> = cloud.iter().map(|p| [p[0], p[1]]).collect();
        let pts = || cloud.iter().copied();
        let pts2 = || xy.iter().copied();
        let mean = {
            let mut m = [0.0f32; 3];
            for p in &cloud {
                for a in 0..3 {
                    m[a] += p[a] / n as f32;
                }
            }
            m
        };
        let frame = Frame {
            origin_mm: mean,
            x: [1.0, 0.0, 0.0],
            y: [0.0, 1.0, 0.0],
            z: [0.0, 0.0, 1.0],
        };
        // Every fit must succeed on its input, or the bench would time an error path.
        plane::fit_tls(pts()).expect("TLS plane");
        plane::fit_z_regression(pts()).expect("z regression");
        quadric::fit_surface(pts(), &frame).expect("quadric");
        let e0 = ellipse::fit_direct(pts2()).expect("direct ellipse");
        let c0 = circle::fit_hyper(pts2()).expect("Hyper circle");
        circle::fit_kasa(pts2()).expect("Kasa circle");
        ellipse::refine_geometric(pts2(), e0, REFINE_MAX_ITER).expect("ellipse refinement");
        circle::refine_geometric(pts2(), c0, REFINE_MAX_ITER).expect("circle refinement");

        g.throughput(Throughput::Elements(n as u64));
        let id = |name: &str| BenchmarkId::new(name, n);
        g.bench_function(id("plane_tls"), |b| {
            b.iter(|| black_box(plane::fit_tls(pts())))
        });
        g.bench_function(id("plane_z_regression"), |b| {
            b.iter(|| black_box(plane::fit_z_regression(pts())))
        });
        g.bench_function(id("quadric"), |b| {
            b.iter(|| black_box(quadric::fit_surface(pts(), &frame)))
        });
        g.bench_function(id("ellipse_direct"), |b| {
            b.iter(|| black_box(ellipse::fit_direct(pts2())))
        });
        g.bench_function(id("ellipse_paper"), |b| {
            b.iter(|| black_box(ellipse::fit_conic_paper(pts2())))
        });
        g.bench_function(id("ellipse_refine"), |b| {
            b.iter(|| black_box(ellipse::refine_geometric(pts2(), e0, REFINE_MAX_ITER)))
        });
        g.bench_function(id("circle_kasa"), |b| {
            b.iter(|| black_box(circle::fit_kasa(pts2())))
        });
        g.bench_function(id("circle_hyper"), |b| {
            b.iter(|| black_box(circle::fit_hyper(pts2())))
        });
        g.bench_function(id("circle_refine"), |b| {
            b.iter(|| black_box(circle::refine_geometric(pts2(), c0, REFINE_MAX_ITER)))
        });
    }
    g.finish();
}

/// The curve fits on a contour-sized input: 64 points (the robust mode's `BINS` sectors) on a
/// noisy ellipse (semi-axes 20 and 8 mm, +-0.3 mm noise) and circle (radius 12 mm), which is
/// what the robust mode fits (twice per ring, and again after outlier removal).
fn contour_fits(c: &mut Criterion) {
    const N: usize = 64;
    let mut rng = ChaCha8Rng::seed_from_u64(support::SEED);
    let mut noisy = |a_mm: f32, b_mm: f32| -> Vec<[f32; 2]> {
        (0..N)
            .map(|i| {
                let t = i as f32 / N as f32 * std::f32::consts::TAU;
                let (ct, st) = (t.cos(), t.sin());
                let (x, y) = (a_mm * ct, b_mm * st);
                let (ca, sa) = (0.3f32.cos(), 0.3f32.sin());
                [
                    -50.0 + x * ca - y * sa + rng.random_range(-0.3..0.3),
                    -10.0 + x * sa + y * ca + rng.random_range(-0.3..0.3),
                ]
            })
            .collect()
    };
    let ell = noisy(20.0, 8.0);
    let circ = noisy(12.0, 12.0);
    let e0 = ellipse::fit_direct(ell.iter().copied()).expect("direct ellipse");
    let c0 = circle::fit_hyper(circ.iter().copied()).expect("Hyper circle");
    ellipse::refine_geometric(ell.iter().copied(), e0, REFINE_MAX_ITER).expect("refinement");
    circle::refine_geometric(circ.iter().copied(), c0, REFINE_MAX_ITER).expect("refinement");
    let mut g = c.benchmark_group("fit_contour");
    g.throughput(Throughput::Elements(N as u64));
    g.bench_function(BenchmarkId::new("ellipse_direct", N), |b| {
        b.iter(|| black_box(ellipse::fit_direct(ell.iter().copied())))
    });
    g.bench_function(BenchmarkId::new("ellipse_refine", N), |b| {
        b.iter(|| {
            black_box(ellipse::refine_geometric(
                ell.iter().copied(),
                e0,
                REFINE_MAX_ITER,
            ))
        })
    });
    g.bench_function(BenchmarkId::new("circle_hyper", N), |b| {
        b.iter(|| black_box(circle::fit_hyper(circ.iter().copied())))
    });
    g.bench_function(BenchmarkId::new("circle_refine", N), |b| {
        b.iter(|| {
            black_box(circle::refine_geometric(
                circ.iter().copied(),
                c0,
                REFINE_MAX_ITER,
            ))
        })
    });
    g.finish();
}

/// Everything after the grid is filled, at 1 mm: robust (gate, RANSAC plane, occluder split,
/// lip surface, contour tracing, contour fits, pose) and paper (plane, conic, pose).
fn finish(c: &mut Criterion, scenes: &[BenchScene]) {
    let mut g = c.benchmark_group("finish");
    for s in scenes {
        g.throughput(Throughput::Elements(s.points as u64));
        for (name, mode) in [("robust", Mode::Robust), ("paper", Mode::Paper)] {
            let cfg = Config {
                voxel_mm: 1.0,
                anchor: Anchor::World,
                mode,
                state: StatePolicy::Given(support::kernel_state(s.state)),
            };
            let mut filled = Estimator::from_storage(run::storage_for(&s.input, None));
            filled.begin(&cfg).expect("valid config");
            run::feed(&mut filled, &s.input, Some(DEFAULT_RING)).expect("frame fits the grid");
            filled.clone().finish().expect("the scene has a posture");
            g.bench_with_input(BenchmarkId::new(name, s.points), &filled, |b, filled| {
                b.iter_batched(
                    || filled.clone(),
                    |mut e| black_box(e.finish()),
                    BatchSize::LargeInput,
                )
            });
        }
    }
    g.finish();
}

/// The posture from a fitted normal: frame, Euler ZYX angles, `T_mp` (size-independent).
fn pose(c: &mut Criterion) {
    let p = [
        [-60.0f32, -10.0, 212.0],
        [-40.0, -12.0, 214.0],
        [-50.0, 2.0, 213.0],
    ];
    let centre = [-50.0f32, -7.0, 213.0];
    c.bench_function("pose/three_point_normal+frame+euler+transform", |b| {
        b.iter(|| {
            let n = three_point_normal(black_box(p[0]), black_box(p[1]), black_box(p[2]))
                .expect("non-collinear");
            let pose = Pose::new(black_box(centre), n, [1.0, 0.0, 0.0]).expect("valid normal");
            black_box((pose.euler_zyx_rad(), pose.transform()))
        })
    });
}

fn stages(c: &mut Criterion) {
    let scenes = scenes();
    deproject(c, &scenes);
    voxel(c, &scenes);
    fits(c, &scenes);
    contour_fits(c);
    finish(c, &scenes);
    pose(c);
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
    targets = stages
}
criterion_main!(benches);
