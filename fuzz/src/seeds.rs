//! The named seed corpora: `corpus/<target>/<name>`, each holding what its name says.
//!
//! `cargo test --manifest-path fuzz/Cargo.toml seeds` checks that every committed seed is
//! exactly what this generator makes (and that the structured ones decode, through `arbitrary`,
//! to the intended input); `MOUTHPOSE_FUZZ_WRITE_SEEDS=1` (re)writes them. Files named
//! `regression_*` are inputs a fuzzer found; they are kept as they are and only checked to
//! decode.

use std::collections::BTreeMap;
use std::fmt::Debug;
use std::path::PathBuf;

use arbitrary::{Arbitrary, Unstructured};
use mouthpose_kernel::camera::Intrinsics;
use mouthpose_kernel::estimate::Mode;
use mouthpose_kernel::pipeline::{Config, Estimator};
use mouthpose_kernel::state::{MouthState, StatePolicy};
use mouthpose_kernel::voxel::{Anchor, Voxel};
use mouthpose_kernel::wire::{
    self, encode_device, encode_host, Capacities, DepthRowData, DeviceMsg, FirmwareVersion,
    FrameEncoder, FrameKind, HostMsg, Info, PointData, SequenceFault, MAX_FRAME_BYTES,
};
use mouthpose_kernel::{ConfigError, Degeneracy, Error};

use crate::input::*;
use crate::scene::Mouth;
use crate::seed::SeedWriter;

/// Writes a value in `arbitrary`'s format (see [`crate::seed`]).
trait Seed {
    fn write(&self, w: &mut SeedWriter);
}

impl Seed for PointIn {
    fn write(&self, w: &mut SeedWriter) {
        match *self {
            PointIn::Raw(p) => {
                w.variant(0, 2);
                p.iter().for_each(|v| {
                    w.f32(*v);
                });
            }
            PointIn::Step(d) => {
                w.variant(1, 2);
                d.iter().for_each(|v| {
                    w.i16(*v);
                });
            }
        }
    }
}

impl Seed for VoxelSize {
    fn write(&self, w: &mut SeedWriter) {
        match *self {
            VoxelSize::Off => {
                w.variant(0, 6);
            }
            VoxelSize::Mm1 => {
                w.variant(1, 6);
            }
            VoxelSize::Mm2 => {
                w.variant(2, 6);
            }
            VoxelSize::Mm3 => {
                w.variant(3, 6);
            }
            VoxelSize::Steps(k) => {
                w.variant(4, 6).u16(k);
            }
            VoxelSize::Bits(v) => {
                w.variant(5, 6).f32(v);
            }
        }
    }
}

impl Seed for AnchorIn {
    fn write(&self, w: &mut SeedWriter) {
        match *self {
            AnchorIn::World => {
                w.variant(0, 3);
            }
            AnchorIn::Open3dOfCloud => {
                w.variant(1, 3);
            }
            AnchorIn::Open3d(m) => {
                w.variant(2, 3);
                m.iter().for_each(|v| {
                    w.f32(*v);
                });
            }
        }
    }
}

fn write_rest<T: Seed>(w: &mut SeedWriter, items: &[T]) {
    for i in items {
        w.more();
        i.write(w);
    }
}

impl Seed for VoxelInput {
    fn write(&self, w: &mut SeedWriter) {
        self.voxel.write(w);
        self.anchor.write(w);
        w.u16(self.capacity);
        write_rest(w, &self.points);
    }
}

impl Seed for PlaneInput {
    fn write(&self, w: &mut SeedWriter) {
        write_rest(w, &self.points);
    }
}

impl Seed for SurfaceSample {
    fn write(&self, w: &mut SeedWriter) {
        match *self {
            SurfaceSample::On { u, v, noise } => {
                w.variant(0, 2).i16(u).i16(v).i8(noise);
            }
            SurfaceSample::Point(p) => {
                w.variant(1, 2);
                p.write(w);
            }
        }
    }
}

impl Seed for QuadricInput {
    fn write(&self, w: &mut SeedWriter) {
        self.origin.iter().for_each(|v| {
            w.i16(*v);
        });
        self.normal.iter().for_each(|v| {
            w.i8(*v);
        });
        self.x_hint.iter().for_each(|v| {
            w.i8(*v);
        });
        self.coeffs.iter().for_each(|v| {
            w.i16(*v);
        });
        write_rest(w, &self.samples);
    }
}

impl Seed for ConicSample {
    fn write(&self, w: &mut SeedWriter) {
        match *self {
            ConicSample::On { t, offset } => {
                w.variant(0, 3).u16(t).i8(offset);
            }
            ConicSample::Raw(p) => {
                w.variant(1, 3);
                p.iter().for_each(|v| {
                    w.f32(*v);
                });
            }
            ConicSample::Step(d) => {
                w.variant(2, 3);
                d.iter().for_each(|v| {
                    w.i8(*v);
                });
            }
        }
    }
}

impl Seed for ConicInput {
    fn write(&self, w: &mut SeedWriter) {
        self.centre.iter().for_each(|v| {
            w.i16(*v);
        });
        self.axes.iter().for_each(|v| {
            w.u16(*v);
        });
        w.i16(self.angle).u8(self.max_iter);
        match self.initial {
            InitialIn::FromFit => {
                w.variant(0, 2);
            }
            InitialIn::Given(v) => {
                w.variant(1, 2);
                v.iter().for_each(|x| {
                    w.f32(*x);
                });
            }
        }
        write_rest(w, &self.samples);
    }
}

impl Seed for Item {
    fn write(&self, w: &mut SeedWriter) {
        match *self {
            Item::Point(p) => {
                w.variant(0, 4);
                p.write(w);
            }
            Item::Run {
                row,
                u_start,
                len,
                depth,
                slope,
            } => {
                w.variant(1, 4)
                    .u16(row)
                    .u16(u_start)
                    .u8(len)
                    .u16(depth)
                    .i8(slope);
            }
            Item::Row {
                row,
                mask_start,
                mask_len,
                depth,
                slope,
            } => {
                w.variant(2, 4)
                    .u16(row)
                    .u16(mask_start)
                    .u16(mask_len)
                    .u16(depth)
                    .i8(slope);
            }
            Item::SkinRun {
                row,
                u_start,
                len,
                depth,
                slope,
            } => {
                w.variant(3, 4)
                    .u16(row)
                    .u16(u_start)
                    .u8(len)
                    .u16(depth)
                    .i8(slope);
            }
        }
    }
}

impl Seed for PipelineInput {
    fn write(&self, w: &mut SeedWriter) {
        self.voxel.write(w);
        self.anchor.write(w);
        w.variant(self.mode as u32, 2);
        w.variant(self.state as u32, 4);
        match self.intrinsics {
            IntrinsicsIn::D405 => {
                w.variant(0, 3);
            }
            IntrinsicsIn::Small { width, height } => {
                w.variant(1, 3).u8(width).u8(height);
            }
            IntrinsicsIn::Raw {
                width,
                height,
                values,
            } => {
                w.variant(2, 3).u16(width).u16(height);
                values.iter().for_each(|v| {
                    w.f32(*v);
                });
            }
        }
        w.u16(self.capacity);
        match self.scene {
            None => {
                w.bool(false);
            }
            Some(m) => {
                w.bool(true).u8(m.state).u16(m.z);
                m.tilt.iter().for_each(|t| {
                    w.i8(*t);
                });
                w.u8(m.width).u8(m.opening).u16(m.seed);
            }
        }
        write_rest(w, &self.items);
    }
}

/// Seeds of one target: name -> bytes.
type Corpus = BTreeMap<&'static str, Vec<u8>>;

/// Adds a structured seed, checking that `arbitrary` reads back exactly `value`.
fn structured<T>(c: &mut Corpus, name: &'static str, value: T)
where
    T: Seed + for<'a> Arbitrary<'a> + PartialEq + Debug,
{
    let mut w = SeedWriter::new();
    value.write(&mut w);
    let bytes = w.into_bytes();
    let back = T::arbitrary_take_rest(Unstructured::new(&bytes)).expect("seed decodes");
    // Bit for bit (NaN fields compare unequal): the decoded input writes the same bytes.
    let mut again = SeedWriter::new();
    back.write(&mut again);
    assert_eq!(
        again.into_bytes(),
        bytes,
        "seed {name} does not decode to its input: {back:?}"
    );
    // Equal as values too, unless a field is NaN.
    #[allow(clippy::eq_op)]
    let comparable = value == value;
    if comparable {
        assert_eq!(back, value, "seed {name} does not decode to its input");
    }
    assert!(c.insert(name, bytes).is_none(), "two seeds named {name}");
}

fn raw(c: &mut Corpus, name: &'static str, bytes: Vec<u8>) {
    assert!(c.insert(name, bytes).is_none(), "two seeds named {name}");
}

fn steps(deltas: &[[i16; 3]]) -> Vec<PointIn> {
    deltas.iter().map(|d| PointIn::Step(*d)).collect()
}

fn voxel_seeds() -> Corpus {
    let mut c = Corpus::new();
    let v = |voxel, anchor, capacity, points| VoxelInput {
        voxel,
        anchor,
        capacity,
        points,
    };
    structured(
        &mut c,
        "cloud_3pts",
        v(
            VoxelSize::Mm1,
            AnchorIn::World,
            64,
            vec![
                PointIn::Raw([0.2, 0.2, 300.2]),
                PointIn::Raw([0.4, 0.6, 300.8]),
                PointIn::Raw([1.5, 0.5, 300.5]),
            ],
        ),
    );
    // A 10 x 10 patch at 0.37 mm pitch: several points per 1 mm voxel.
    let patch: Vec<[i16; 3]> = (0..100)
        .map(|i| {
            if i % 10 == 0 {
                [-333, 37, 5]
            } else {
                [37, 0, 1]
            }
        })
        .collect();
    structured(
        &mut c,
        "patch_100pts_1mm",
        v(VoxelSize::Mm1, AnchorIn::World, 512, steps(&patch)),
    );
    structured(
        &mut c,
        "patch_100pts_open3d_2mm",
        v(VoxelSize::Mm2, AnchorIn::Open3dOfCloud, 512, steps(&patch)),
    );
    structured(
        &mut c,
        "patch_100pts_steps_0_05mm",
        v(
            VoxelSize::Steps(0),
            AnchorIn::Open3d([-10.0, -10.0, 290.0]),
            4095,
            steps(&patch),
        ),
    );
    structured(
        &mut c,
        "nan_inf_huge_subnormal",
        v(
            VoxelSize::Mm1,
            AnchorIn::World,
            64,
            vec![
                PointIn::Raw([f32::NAN, 0.0, 300.0]),
                PointIn::Raw([0.0, f32::INFINITY, 300.0]),
                PointIn::Raw([0.0, 0.0, f32::NEG_INFINITY]),
                PointIn::Raw([1.0e38, 0.0, 300.0]),
                PointIn::Raw([1.0e6, -1.0e6, 300.0]),
                PointIn::Raw([1.0e-40, -1.0e-40, 300.0]),
                PointIn::Step([1, 1, 1]),
            ],
        ),
    );
    structured(
        &mut c,
        "voxel_off_keeps_order",
        v(
            VoxelSize::Off,
            AnchorIn::World,
            3,
            steps(&[[300, 0, 0], [-200, 0, 0], [0, 5, 0], [1, 1, 1]]),
        ),
    );
    structured(
        &mut c,
        "grid_full_capacity_2",
        v(
            VoxelSize::Mm3,
            AnchorIn::World,
            1,
            steps(&[[1000, 0, 0]; 8]),
        ),
    );
    structured(
        &mut c,
        "invalid_voxel_nan",
        v(
            VoxelSize::Bits(f32::NAN),
            AnchorIn::World,
            8,
            steps(&[[1, 1, 1]]),
        ),
    );
    structured(
        &mut c,
        "invalid_anchor_inf",
        v(
            VoxelSize::Mm1,
            AnchorIn::Open3d([0.0, f32::INFINITY, 0.0]),
            8,
            steps(&[[1, 1, 1]]),
        ),
    );
    structured(
        &mut c,
        "far_voxels_out_of_i16",
        v(
            VoxelSize::Steps(0),
            AnchorIn::World,
            64,
            vec![
                PointIn::Raw([1637.0, 0.0, 300.0]),
                PointIn::Raw([1639.0, 0.0, 300.0]),
                PointIn::Raw([-1639.0, 0.0, 300.0]),
            ],
        ),
    );
    c
}

fn plane_seeds() -> Corpus {
    let mut c = Corpus::new();
    // A tilted 5 x 5 grid: x steps 1 mm with z rising 0.3 mm, rows 1 mm apart in y.
    let tilted: Vec<[i16; 3]> = (0..25)
        .map(|i| {
            if i % 5 == 0 {
                [-400, 100, -120 + 20]
            } else {
                [100, 0, 30]
            }
        })
        .collect();
    structured(
        &mut c,
        "tilted_grid_25pts",
        PlaneInput {
            points: steps(&tilted),
        },
    );
    structured(
        &mut c,
        "collinear_10pts",
        PlaneInput {
            points: steps(&[[100, 50, 10]; 10]),
        },
    );
    structured(
        &mut c,
        "coincident_5pts",
        PlaneInput {
            points: steps(&[[0, 0, 0]; 5]),
        },
    );
    structured(
        &mut c,
        "two_points",
        PlaneInput {
            points: steps(&[[100, 0, 0], [0, 100, 0]]),
        },
    );
    structured(&mut c, "empty", PlaneInput { points: vec![] });
    structured(
        &mut c,
        "nan_point",
        PlaneInput {
            points: vec![
                PointIn::Step([100, 0, 0]),
                PointIn::Raw([f32::NAN, 0.0, 0.0]),
                PointIn::Step([0, 100, 0]),
                PointIn::Step([50, 50, 50]),
            ],
        },
    );
    structured(
        &mut c,
        "huge_coordinates",
        PlaneInput {
            points: vec![
                PointIn::Raw([1.0e20, 0.0, 300.0]),
                PointIn::Raw([0.0, 1.0e20, 300.0]),
                PointIn::Raw([-1.0e20, -1.0e20, 1.0e20]),
            ],
        },
    );
    c
}

fn quadric_seeds() -> Corpus {
    let mut c = Corpus::new();
    let grid = |n: i16, pitch: i16, noise: bool| -> Vec<SurfaceSample> {
        (0..n * n)
            .map(|i| SurfaceSample::On {
                u: (i % n - n / 2) * pitch,
                v: (i / n - n / 2) * pitch,
                noise: if noise { ((i * 37) % 11 - 5) as i8 } else { 0 },
            })
            .collect()
    };
    let q = |coeffs, samples| QuadricInput {
        origin: [0, 0, 0],
        normal: [0, 0, -1],
        x_hint: [1, 0, 0],
        coeffs,
        samples,
    };
    structured(
        &mut c,
        "bowl_36pts",
        q([100, 5, -3, 20, 4, 15], grid(6, 400, false)),
    );
    structured(
        &mut c,
        "bowl_noisy_64pts",
        q([0, 0, 0, 30, 0, 20], grid(8, 300, true)),
    );
    structured(&mut c, "flat_36pts", q([0; 6], grid(6, 400, false)));
    structured(
        &mut c,
        "tilted_frame_49pts",
        QuadricInput {
            origin: [100, -50, 200],
            normal: [1, -2, -9],
            x_hint: [1, 1, 0],
            coeffs: [0, 0, 0, 10, 10, 10],
            samples: grid(7, 350, true),
        },
    );
    let line: Vec<SurfaceSample> = (0..20)
        .map(|i| SurfaceSample::On {
            u: i * 100,
            v: 0,
            noise: 0,
        })
        .collect();
    structured(&mut c, "line_singular", q([0, 0, 0, 10, 0, 0], line));
    structured(
        &mut c,
        "five_points",
        q([0; 6], grid(6, 400, false).into_iter().take(5).collect()),
    );
    let mut with_nan = grid(6, 400, false);
    with_nan.insert(
        3,
        SurfaceSample::Point(PointIn::Raw([0.0, f32::NAN, 300.0])),
    );
    structured(&mut c, "nan_point", q([0; 6], with_nan));
    c
}

fn conic_seeds(circle: bool) -> Corpus {
    let mut c = Corpus::new();
    let around = |n: u16, span: u16, noisy: bool| -> Vec<ConicSample> {
        (0..n)
            .map(|i| ConicSample::On {
                t: (u32::from(span) * u32::from(i) / u32::from(n)) as u16,
                offset: if noisy { ((i * 29) % 13) as i8 - 6 } else { 0 },
            })
            .collect()
    };
    let input = |axes: [u16; 2], max_iter, initial, samples| ConicInput {
        centre: [120, -340],
        axes,
        angle: 3000,
        max_iter,
        initial,
        samples,
    };
    let axes = if circle {
        [20_000, 20_000]
    } else {
        [25_000, 10_000]
    };
    let (full, arc) = if circle {
        ("circle_r20_24pts", "arc_90deg_16pts")
    } else {
        ("ellipse_25x10_24pts", "arc_120deg_16pts")
    };
    structured(
        &mut c,
        full,
        input(axes, 25, InitialIn::FromFit, around(24, 65535, false)),
    );
    structured(
        &mut c,
        "noisy_full_40pts",
        input(axes, 25, InitialIn::FromFit, around(40, 65535, true)),
    );
    let arc_span = if circle { 16384 } else { 21845 };
    structured(
        &mut c,
        arc,
        input(axes, 25, InitialIn::FromFit, around(16, arc_span, true)),
    );
    structured(
        &mut c,
        "no_refinement_steps",
        input(axes, 0, InitialIn::FromFit, around(12, 65535, true)),
    );
    let line: Vec<ConicSample> = (0..10).map(|_| ConicSample::Step([10, 5])).collect();
    structured(
        &mut c,
        "collinear_10pts",
        input(axes, 25, InitialIn::FromFit, line),
    );
    structured(
        &mut c,
        "too_few_points",
        input(axes, 25, InitialIn::FromFit, around(2, 65535, false)),
    );
    let mut nan = around(12, 65535, false);
    nan.insert(5, ConicSample::Raw([f32::NAN, 1.0]));
    structured(
        &mut c,
        "nan_point",
        input(axes, 25, InitialIn::FromFit, nan),
    );
    structured(
        &mut c,
        "given_start_negative_axis",
        input(
            axes,
            10,
            InitialIn::Given([1.2, -3.4, -20.0, 10.0, 0.0]),
            around(24, 65535, true),
        ),
    );
    structured(
        &mut c,
        "given_start_nan",
        input(
            axes,
            10,
            InitialIn::Given([f32::NAN, -3.4, 20.0, 10.0, 0.0]),
            around(24, 65535, true),
        ),
    );
    structured(
        &mut c,
        "given_start_far",
        input(
            axes,
            40,
            InitialIn::Given([500.0, 500.0, 3.0, 2.0, 1.0]),
            around(24, 65535, true),
        ),
    );
    c
}

fn pipeline_seeds() -> Corpus {
    let mut c = Corpus::new();
    let base = PipelineInput {
        voxel: VoxelSize::Mm1,
        anchor: AnchorIn::World,
        mode: ModeIn::Robust,
        state: StateIn::Auto,
        intrinsics: IntrinsicsIn::D405,
        capacity: 8000,
        scene: None,
        items: vec![],
    };
    let scene = |state: u8, opening: u8| MouthIn {
        state,
        z: 20_000,
        tilt: [20, -12],
        width: 160,
        opening,
        seed: 7,
    };
    let with = |f: &dyn Fn(&mut PipelineInput)| {
        let mut p = base.clone();
        f(&mut p);
        p
    };
    structured(
        &mut c,
        "scene_closed",
        with(&|p| p.scene = Some(scene(0, 0))),
    );
    structured(
        &mut c,
        "scene_half_open",
        with(&|p| p.scene = Some(scene(1, 32))),
    );
    structured(
        &mut c,
        "scene_open",
        with(&|p| p.scene = Some(scene(2, 160))),
    );
    structured(
        &mut c,
        "scene_open_given_open",
        with(&|p| {
            p.scene = Some(scene(2, 160));
            p.state = StateIn::Open;
        }),
    );
    structured(
        &mut c,
        "scene_half_open_paper_2mm",
        with(&|p| {
            p.scene = Some(scene(1, 32));
            p.mode = ModeIn::Paper;
            p.voxel = VoxelSize::Mm2;
        }),
    );
    structured(
        &mut c,
        "scene_closed_open3d_voxel_off",
        with(&|p| {
            p.scene = Some(scene(0, 0));
            p.anchor = AnchorIn::Open3dOfCloud;
            p.voxel = VoxelSize::Off;
        }),
    );
    structured(
        &mut c,
        "scene_open_grid_overflow",
        with(&|p| {
            p.scene = Some(scene(2, 160));
            p.capacity = 0;
        }),
    );
    structured(
        &mut c,
        "scene_closed_given_open_plus_points",
        with(&|p| {
            p.scene = Some(scene(0, 0));
            p.state = StateIn::Open;
            p.items = vec![
                Item::Point(PointIn::Raw([0.0, 0.0, 270.0])),
                Item::Point(PointIn::Step([50, 0, 0])),
                Item::Point(PointIn::Raw([f32::NAN, 0.0, 0.0])),
            ];
        }),
    );
    // Depth runs and rows of a small image: a 20 x 12 px patch 300 mm away (3000 counts).
    let runs: Vec<Item> = (0..12)
        .map(|r| Item::Run {
            row: 10 + r,
            u_start: 10,
            len: 20,
            depth: 3000 + r * 3,
            slope: 1,
        })
        .collect();
    structured(
        &mut c,
        "depth_runs_small_image",
        with(&|p| {
            p.intrinsics = IntrinsicsIn::Small {
                width: 63,
                height: 47,
            };
            p.items = runs.clone();
        }),
    );
    let rows: Vec<Item> = (0..24)
        .map(|r| Item::Row {
            row: 220 + r,
            mask_start: 400,
            mask_len: 48,
            depth: 3000 + r * 2,
            slope: -1,
        })
        .collect();
    structured(&mut c, "depth_rows_d405", with(&|p| p.items = rows.clone()));
    // A mouth scene with a skin ring: a tilted patch of skin around it, every other row.
    let ring: Vec<Item> = (0..30)
        .map(|r| Item::SkinRun {
            row: 190 + 2 * r,
            u_start: 360,
            len: 120,
            depth: 3000 + r * 12,
            slope: 1,
        })
        .collect();
    structured(
        &mut c,
        "scene_with_skin_ring",
        with(&|p| {
            p.scene = Some(scene(0, 0));
            p.items = ring.clone();
        }),
    );
    structured(
        &mut c,
        "depth_run_outside_image",
        with(&|p| {
            p.intrinsics = IntrinsicsIn::Small {
                width: 15,
                height: 15,
            };
            p.items = vec![
                Item::Run {
                    row: 16,
                    u_start: 0,
                    len: 4,
                    depth: 3000,
                    slope: 0,
                },
                Item::Run {
                    row: 0,
                    u_start: 14,
                    len: 4,
                    depth: 3000,
                    slope: 0,
                },
            ];
        }),
    );
    structured(
        &mut c,
        "invalid_intrinsics_zero_focal",
        with(&|p| {
            p.intrinsics = IntrinsicsIn::Raw {
                width: 64,
                height: 48,
                values: [0.0, 400.0, 32.0, 24.0, 0.1],
            };
            p.items = vec![Item::Run {
                row: 1,
                u_start: 1,
                len: 4,
                depth: 3000,
                slope: 0,
            }];
        }),
    );
    structured(
        &mut c,
        "invalid_voxel_negative",
        with(&|p| p.voxel = VoxelSize::Bits(-1.0)),
    );
    c
}

fn host_frame(msg: &HostMsg<'_>) -> Vec<u8> {
    let mut f = [0u8; MAX_FRAME_BYTES];
    let n = encode_host(msg, &mut f).expect("encodes");
    f[..n].to_vec()
}

fn device_frame(msg: &DeviceMsg<'_>) -> Vec<u8> {
    let mut f = [0u8; MAX_FRAME_BYTES];
    let n = encode_device(msg, &mut f).expect("encodes");
    f[..n].to_vec()
}

/// The message bytes inside a frame.
fn message(frame: &[u8]) -> Vec<u8> {
    let mut body = frame[..frame.len() - 1].to_vec();
    wire::unframe(&mut body).expect("unframes").to_vec()
}

fn small_intrinsics() -> Intrinsics {
    IntrinsicsIn::Small {
        width: 63,
        height: 47,
    }
    .intrinsics()
}

fn configure(intrinsics: Intrinsics) -> HostMsg<'static> {
    HostMsg::Configure {
        intrinsics,
        config: Config::default(),
    }
}

fn ring(n: usize, r_mm: f32) -> Vec<[f32; 3]> {
    (0..n)
        .map(|i| {
            let t = i as f32 * core::f32::consts::TAU / n as f32;
            [
                r_mm * t.cos(),
                r_mm * t.sin(),
                300.0 + 0.3 * (2.0 * t).cos(),
            ]
        })
        .collect()
}

fn point_frame(seq: u32, cloud: &[[f32; 3]]) -> Vec<Vec<u8>> {
    let mut enc = FrameEncoder::points(seq, cloud).expect("encodes");
    let mut out = [0u8; MAX_FRAME_BYTES];
    let mut frames = Vec::new();
    while let Some(r) = enc.next_frame(&mut out) {
        frames.push(out[..r.expect("encodes")].to_vec());
    }
    frames
}

/// A 64 x 48 px depth image: a 20 x 14 px masked patch, depth 3000 + small slopes.
fn small_depth_image() -> (Vec<u16>, Vec<u8>) {
    let (w, h) = (64usize, 48usize);
    let mut depth = vec![0u16; w * h];
    let mut mask = vec![0u8; w * h];
    for v in 17..31 {
        for u in 22..42 {
            let i = v * w + u;
            mask[i] = 1;
            depth[i] = if (u + v) % 17 == 0 {
                0
            } else {
                (3000 + u + 2 * v) as u16
            };
        }
    }
    (depth, mask)
}

fn depth_frame(seq: u32) -> Vec<Vec<u8>> {
    let (depth, mask) = small_depth_image();
    let mut enc = FrameEncoder::depth_rows(seq, 64, &depth, &mask).expect("encodes");
    let mut out = [0u8; MAX_FRAME_BYTES];
    let mut frames = Vec::new();
    while let Some(r) = enc.next_frame(&mut out) {
        frames.push(out[..r.expect("encodes")].to_vec());
    }
    frames
}

fn example_estimate() -> mouthpose_kernel::Estimate {
    let m = Mouth {
        state: MouthState::Open,
        centre_mm: [0.0, 0.0, 280.0],
        tilt_rad: [0.1, -0.05],
        half_width_mm: 25.0,
        opening_mm: 24.0,
        seed: 1,
    };
    let mut est = Estimator::from_storage(vec![Voxel::EMPTY; 8192]);
    est.begin(&Config {
        state: StatePolicy::Given(MouthState::Open),
        ..Config::default()
    })
    .expect("valid");
    for p in m.cloud() {
        est.push_point(p);
    }
    est.finish().expect("the scene estimates")
}

fn wire_seeds() -> Corpus {
    let mut c = Corpus::new();
    let hello = host_frame(&HostMsg::Hello {
        protocol: wire::PROTOCOL_VERSION,
    });
    raw(&mut c, "hello_frame", hello.clone());
    raw(&mut c, "hello_message", message(&hello));
    raw(
        &mut c,
        "ping_message",
        message(&host_frame(&HostMsg::Ping { nonce: 0xDEAD_BEEF })),
    );
    raw(
        &mut c,
        "configure_message",
        message(&host_frame(&configure(small_intrinsics()))),
    );
    raw(
        &mut c,
        "configure_open3d_paper_message",
        message(&host_frame(&HostMsg::Configure {
            intrinsics: D405,
            config: Config {
                voxel_mm: 2.0,
                anchor: Anchor::Open3d {
                    min_bound_mm: [-30.0, -20.0, 250.0],
                },
                mode: Mode::Paper,
                state: StatePolicy::Given(MouthState::HalfOpen),
            },
        })),
    );
    raw(
        &mut c,
        "begin_frame_message",
        message(&host_frame(&HostMsg::BeginFrame {
            seq: 7,
            kind: FrameKind::DepthRows,
            points: 280,
        })),
    );
    let frames = point_frame(3, &ring(5, 4.0));
    raw(&mut c, "point_chunk_5pts_message", message(&frames[1]));
    raw(&mut c, "point_frame_5pts_stream", frames.concat());
    let mut buf = [0u8; 64];
    let (extremes, _) = PointData::pack(
        &[[i32::MAX, i32::MIN, 0], [i32::MIN, i32::MAX, -1]],
        &mut buf,
    );
    raw(
        &mut c,
        "point_chunk_extremes_message",
        message(&host_frame(&HostMsg::PointChunk {
            seq: 1,
            chunk: 0,
            points: extremes,
        })),
    );
    let dframes = depth_frame(4);
    raw(&mut c, "depth_rows_chunk_message", message(&dframes[1]));
    raw(
        &mut c,
        "depth_rows_chunk_row_912_message",
        message(&host_frame(&HostMsg::DepthRowsChunk {
            seq: 1,
            chunk: 0,
            rows: DepthRowData::from_bytes(&[0x90, 0x07, 1, 0, 1, 3]),
        })),
    );
    raw(
        &mut c,
        "end_frame_message",
        message(&host_frame(&HostMsg::EndFrame { seq: 7, chunks: 3 })),
    );
    raw(
        &mut c,
        "skin_rows_chunk_message",
        message(&host_frame(&HostMsg::SkinRowsChunk {
            seq: 7,
            chunk: 2,
            rows: DepthRowData::from_bytes(&[0xF0, 0x01, 1, 0x80, 0x03, 3, 0xB9, 0x17, 3, 5]),
        })),
    );
    raw(
        &mut c,
        "info_message",
        message(&device_frame(&DeviceMsg::Info(Info {
            protocol: wire::PROTOCOL_VERSION,
            firmware: FirmwareVersion {
                major: 0,
                minor: 1,
                patch: 0,
            },
            board: "fuzz-board",
            capacities: Capacities {
                voxel_cells: 4096,
                max_frame_bytes: 1024,
                max_points_per_chunk: 64,
                max_chunk_data_bytes: 960,
            },
        }))),
    );
    raw(
        &mut c,
        "result_estimate_message",
        message(&device_frame(&DeviceMsg::Result {
            seq: 9,
            outcome: Ok(example_estimate()),
        })),
    );
    raw(
        &mut c,
        "result_error_message",
        message(&device_frame(&DeviceMsg::Result {
            seq: 9,
            outcome: Err(Error::Degenerate(Degeneracy::NoContour)),
        })),
    );
    raw(
        &mut c,
        "config_rejected_message",
        message(&device_frame(&DeviceMsg::ConfigRejected {
            error: ConfigError::VoxelSize,
        })),
    );
    raw(
        &mut c,
        "out_of_sequence_message",
        message(&device_frame(&DeviceMsg::OutOfSequence {
            seq: 3,
            fault: SequenceFault::ChunkSkipped {
                expected: 1,
                got: 2,
            },
        })),
    );
    raw(
        &mut c,
        "malformed_message",
        message(&device_frame(&DeviceMsg::Malformed {
            tag: 5,
            dropped: Some(3),
        })),
    );
    raw(&mut c, "unknown_tag_message", vec![0x30]);
    let mut stream = hello.clone();
    stream.extend_from_slice(&[0x12, 0x34, 0x56, 0x00, 0x00]);
    stream.extend(frames.concat());
    raw(&mut c, "session_with_garbage_stream", stream);
    let mut oversize = vec![0xAB; 1100];
    oversize.push(0);
    oversize.extend_from_slice(&hello);
    raw(&mut c, "oversize_then_hello_stream", oversize);
    c
}

fn session(parts: &[Vec<u8>]) -> Vec<u8> {
    let mut s = vec![0u8]; // mode: raw stream
    for p in parts {
        s.extend_from_slice(p);
    }
    s
}

fn service_seeds() -> Corpus {
    let mut c = Corpus::new();
    let hello = host_frame(&HostMsg::Hello {
        protocol: wire::PROTOCOL_VERSION,
    });
    let ping = host_frame(&HostMsg::Ping { nonce: 42 });
    let conf_d405 = host_frame(&configure(D405));
    let conf_small = host_frame(&configure(small_intrinsics()));
    raw(
        &mut c,
        "hello_ping",
        session(&[hello.clone(), ping.clone()]),
    );
    raw(
        &mut c,
        "hello_version_2",
        session(&[host_frame(&HostMsg::Hello { protocol: 2 })]),
    );
    raw(
        &mut c,
        "configure_point_frame",
        session(&[conf_d405.clone(), point_frame(1, &ring(40, 6.0)).concat()]),
    );
    raw(
        &mut c,
        "configure_depth_rows_frame",
        session(&[conf_small.clone(), depth_frame(2).concat()]),
    );
    raw(
        &mut c,
        "frame_before_configure",
        session(&[point_frame(1, &ring(8, 6.0)).concat(), ping.clone()]),
    );
    raw(
        &mut c,
        "garbage_then_ping",
        session(&[
            vec![0x12, 0x34, 0x56, 0x00, 0x77, 0x00, 0x01, 0x02, 0x00],
            ping.clone(),
        ]),
    );
    let mut oversize = vec![0xAB; 1100];
    oversize.push(0);
    raw(
        &mut c,
        "oversize_then_hello",
        session(&[oversize, hello.clone()]),
    );
    // Frame 1 opened and half sent, frame 2 aborts it, Configure mid-frame is Busy.
    let f1 = point_frame(1, &ring(70, 6.0));
    let f2 = point_frame(2, &ring(20, 6.0));
    raw(
        &mut c,
        "aborted_frame_and_busy_configure",
        session(&[
            conf_d405.clone(),
            f1[0].clone(),
            f1[1].clone(),
            f2[0].clone(),
            conf_d405.clone(),
            ping.clone(),
            f2[1..].concat(),
        ]),
    );
    let mut corrupted = depth_frame(3);
    let k = corrupted[2].len() / 2;
    corrupted[2][k] ^= 0x40;
    raw(
        &mut c,
        "corrupted_chunk_then_frame",
        session(&[
            conf_small.clone(),
            corrupted.concat(),
            depth_frame(4).concat(),
        ]),
    );
    let mut lost = depth_frame(5);
    lost.remove(lost.len() - 2);
    raw(
        &mut c,
        "lost_last_chunk",
        session(&[conf_small.clone(), lost.concat()]),
    );
    // Message mode: bodies framed by the harness, one garbage record (bit 15).
    let mut records = vec![1u8];
    let mut rec = |body: &[u8], garbage: bool| {
        let len = body.len() as u16 | if garbage { 0x8000 } else { 0 };
        records.extend_from_slice(&len.to_le_bytes());
        records.extend_from_slice(body);
    };
    rec(&message(&conf_small), false);
    for f in depth_frame(6) {
        rec(&message(&f), false);
    }
    rec(&[0x55, 0x00, 0x66], true);
    rec(&[0x02, 0x01], false); // a Configure that does not decode
    rec(&[0x30], false); // unknown tag
    rec(&message(&ping), false);
    raw(&mut c, "message_records", records);
    c
}

fn corpora() -> BTreeMap<&'static str, Corpus> {
    BTreeMap::from([
        ("wire_decode", wire_seeds()),
        ("service_session", service_seeds()),
        ("voxel_grid", voxel_seeds()),
        ("fit_plane", plane_seeds()),
        ("fit_quadric", quadric_seeds()),
        ("fit_circle", conic_seeds(true)),
        ("fit_ellipse", conic_seeds(false)),
        ("pipeline", pipeline_seeds()),
    ])
}

/// Decodes a committed structured file with the target's input type.
fn decodes(target: &str, bytes: &[u8]) -> bool {
    let u = || Unstructured::new(bytes);
    match target {
        "voxel_grid" => VoxelInput::arbitrary_take_rest(u()).is_ok(),
        "fit_plane" => PlaneInput::arbitrary_take_rest(u()).is_ok(),
        "fit_quadric" => QuadricInput::arbitrary_take_rest(u()).is_ok(),
        "fit_circle" | "fit_ellipse" => ConicInput::arbitrary_take_rest(u()).is_ok(),
        "pipeline" => PipelineInput::arbitrary_take_rest(u()).is_ok(),
        _ => true,
    }
}

#[test]
fn corpus_is_up_to_date() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("corpus");
    let write = std::env::var_os("MOUTHPOSE_FUZZ_WRITE_SEEDS").is_some_and(|v| v == "1");
    let mut stale = Vec::new();
    for (target, seeds) in corpora() {
        let dir = root.join(target);
        if write {
            std::fs::create_dir_all(&dir).expect("corpus directory");
        }
        for (name, bytes) in &seeds {
            assert!(
                bytes.len() <= 16 * 1024,
                "{target}/{name}: {} bytes, not a small seed",
                bytes.len()
            );
            let path = dir.join(name);
            if write {
                std::fs::write(&path, bytes).expect("write seed");
            } else if std::fs::read(&path).ok().as_ref() != Some(bytes) {
                stale.push(format!("{target}/{name}"));
            }
        }
        // Nothing else in the directory but regression inputs (which must still decode).
        for entry in std::fs::read_dir(&dir).expect("corpus directory exists") {
            let entry = entry.expect("directory entry");
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.starts_with("regression_") {
                let bytes = std::fs::read(entry.path()).expect("read");
                assert!(decodes(target, &bytes), "{target}/{name} no longer decodes");
            } else if !seeds.contains_key(name.as_str()) {
                stale.push(format!("{target}/{name} (not made by the generator)"));
            }
        }
    }
    assert!(
        stale.is_empty(),
        "stale seeds (run MOUTHPOSE_FUZZ_WRITE_SEEDS=1 cargo test --manifest-path fuzz/Cargo.toml seeds): {stale:?}"
    );
}

#[test]
fn seed_writer_matches_arbitrary_for_every_variant_index() {
    for variants in 1..=8u32 {
        for i in 0..variants {
            let mut w = SeedWriter::new();
            w.variant(i, variants);
            let b = w.into_bytes();
            let v = u32::from_le_bytes(b[..4].try_into().unwrap());
            assert_eq!(((u64::from(v) * u64::from(variants)) >> 32) as u32, i);
        }
    }
}
