//! Scene-level tests of the generator.
//!
//! Scenes are expensive in a debug build (about a second each), so most tests share one set,
//! generated once ([`shared`]).

use std::collections::HashSet;
use std::path::PathBuf;
use std::sync::OnceLock;

use clap::Parser;

use super::*;

type V3 = [f64; 3];

fn p64(p: [f32; 3]) -> V3 {
    [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]
}
fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}

/// A named scene of the shared set.
struct Case {
    name: &'static str,
    spec: SceneSpec,
    seed: u64,
    scene: Scene,
}

fn spec(state: MouthState, poor_seg: Option<PoorSeg>, spoon: bool, range_mm: f64) -> SceneSpec {
    SceneSpec {
        state,
        poor_seg,
        spoon,
        max_tilt_deg: 35.0,
        range_mm: [range_mm, range_mm],
    }
}

/// The shared scenes: every state clean at 200 and 350 mm, each poor-segmentation mode, and a
/// spoon in front of each state.
fn shared() -> &'static [Case] {
    static CASES: OnceLock<Vec<Case>> = OnceLock::new();
    CASES.get_or_init(|| {
        use MouthState::*;
        let list: Vec<(&'static str, SceneSpec, u64)> = vec![
            ("closed_200", spec(Closed, None, false, 200.0), 11),
            ("closed_350", spec(Closed, None, false, 350.0), 12),
            ("half_open_200", spec(HalfOpen, None, false, 200.0), 13),
            ("half_open_350", spec(HalfOpen, None, false, 350.0), 14),
            ("open_200", spec(Open, None, false, 200.0), 15),
            ("open_350", spec(Open, None, false, 350.0), 16),
            (
                "half_open_erode",
                spec(HalfOpen, Some(PoorSeg::Erode), false, 300.0),
                17,
            ),
            (
                "closed_dilate",
                spec(Closed, Some(PoorSeg::Dilate), false, 250.0),
                18,
            ),
            (
                "closed_leak",
                spec(Closed, Some(PoorSeg::Leak), false, 220.0),
                19,
            ),
            (
                "half_open_leak",
                spec(HalfOpen, Some(PoorSeg::Leak), false, 300.0),
                20,
            ),
            (
                "open_leak",
                spec(Open, Some(PoorSeg::Leak), false, 350.0),
                21,
            ),
            ("closed_spoon", spec(Closed, None, true, 260.0), 22),
            ("half_open_spoon", spec(HalfOpen, None, true, 240.0), 23),
            ("open_spoon", spec(Open, None, true, 280.0), 24),
        ];
        let threads = std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .min(list.len());
        let next = std::sync::atomic::AtomicUsize::new(0);
        let done = std::sync::Mutex::new(Vec::new());
        std::thread::scope(|scope| {
            for _ in 0..threads {
                scope.spawn(|| loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some((name, spec, seed)) = list.get(i) else {
                        break;
                    };
                    let scene = generate_on(spec, *seed, 1);
                    done.lock().unwrap().push((
                        i,
                        Case {
                            name,
                            spec: spec.clone(),
                            seed: *seed,
                            scene,
                        },
                    ));
                });
            }
        });
        let mut cases = done.into_inner().unwrap();
        cases.sort_by_key(|(i, _)| *i);
        cases.into_iter().map(|(_, c)| c).collect()
    })
}

fn case(name: &str) -> &'static Case {
    shared()
        .iter()
        .find(|c| c.name == name)
        .expect("a shared case")
}

/// Masked valid points with their true surfaces.
fn masked_points(scene: &Scene) -> Vec<(V3, Surface)> {
    let k = scene.intrinsics;
    let w = scene.depth.width as usize;
    let mut out = Vec::new();
    for (i, (&d, &m)) in scene.depth.data.iter().zip(&scene.mask.data).enumerate() {
        if m != 0 && d != 0 {
            let p = k.deproject(
                (i % w) as f32,
                (i / w) as f32,
                f32::from(d) * k.depth_unit_mm,
            );
            out.push((p64(p), scene.surfaces[i]));
        }
    }
    out
}

/// Signed distance of `p` from the plane through the truth centre along the truth normal, mm
/// (positive towards the camera).
fn height(scene: &Scene, p: V3) -> f64 {
    dot(sub(p, scene.truth.centre_mm), scene.truth.normal)
}

fn quantile(mut v: Vec<f64>, q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

#[test]
fn same_seed_gives_identical_bytes_on_any_number_of_threads() {
    for c in [case("open_spoon"), case("half_open_leak")] {
        let again = generate_on(&c.spec, c.seed, 3);
        assert_eq!(again.depth, c.scene.depth, "{}", c.name);
        assert_eq!(again.mask, c.scene.mask, "{}", c.name);
        assert_eq!(again.surfaces, c.scene.surfaces, "{}", c.name);
        let bits = |s: &Scene| {
            s.cloud_mm
                .iter()
                .flat_map(|p| p.map(f32::to_bits))
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&again), bits(&c.scene), "{}", c.name);
        assert_eq!(
            serde_json::to_string(&again.truth).unwrap(),
            serde_json::to_string(&c.scene.truth).unwrap()
        );
    }
    // Another seed gives another scene.
    let c = case("open_spoon");
    assert_ne!(generate_on(&c.spec, c.seed + 1, 2).depth, c.scene.depth);
}

#[test]
fn truth_normal_is_unit_towards_the_camera_and_within_the_tilt() {
    // Many poses (cheap), at two tilt limits.
    for max_tilt_deg in [35.0, 10.0] {
        for seed in 0..2000 {
            let mut rng = scene_rng(seed, 0);
            let camera = render::Camera::sample(&mut rng);
            let pose = render::Pose::sample(&mut rng, &camera, max_tilt_deg, [200.0, 350.0]);
            let n = pose.normal();
            assert!((norm(n) - 1.0).abs() < 1e-12);
            assert!(n[2] < 0.0);
            let tilt = (-n[2]).acos().to_degrees();
            assert!(tilt <= max_tilt_deg + 1e-9, "seed {seed}: tilt {tilt}");
            assert!(pose.ypr_deg.iter().all(|a| a.abs() <= max_tilt_deg + 1e-9));
            let [u, v] = camera.project(pose.centre_mm).unwrap();
            assert!(
                (u - camera.ppx).abs() <= 0.2 * 848.0 + 1e-6
                    && (v - camera.ppy).abs() <= 0.2 * 480.0 + 1e-6
            );
        }
    }
    // And what the scenes record.
    for c in shared() {
        let t = &c.scene.truth;
        assert!(
            (norm(t.normal) - 1.0).abs() < 1e-12 && t.normal[2] < 0.0,
            "{}",
            c.name
        );
        assert!(
            (-t.normal[2]).acos().to_degrees() <= c.spec.max_tilt_deg + 1e-6,
            "{}",
            c.name
        );
        let ypr = t.head_ypr_deg.unwrap().map(f64::to_radians);
        let n = render::Pose::new(ypr, t.centre_mm).normal();
        assert!(
            norm(sub(n, t.normal)) < 1e-5,
            "{}: normal = R (0, 0, -1)",
            c.name
        );
        assert_eq!(t.range_mm, Some(c.spec.range_mm[0]));
        assert!((t.centre_mm[2] - c.spec.range_mm[0]).abs() < 1e-3);
    }
}

#[test]
fn mask_size_is_realistic_for_each_state_and_range() {
    // Lips + opening: about 1,400-3,200 px for a closed mouth at 200 mm (1,000-4,000 allowed),
    // 2,500-5,800 px for an opening at 200 mm, and about a third of that at 350 mm.
    let bounds = [
        ("closed_200", 1000, 4000),
        ("closed_350", 350, 1400),
        ("half_open_200", 1800, 7500),
        ("half_open_350", 600, 2500),
        ("open_200", 1800, 7500),
        ("open_350", 600, 2500),
    ];
    for (name, lo, hi) in bounds {
        let s = &case(name).scene;
        let n = s.mask.data.iter().filter(|&&m| m != 0).count();
        assert!((lo..=hi).contains(&n), "{name}: {n} mask pixels");
        assert!(
            s.cloud_mm.len() > n * 8 / 10,
            "{name}: most masked pixels have depth"
        );
        assert!(s.mask.data.iter().all(|&m| m == 0 || m == 255));
    }
    // Farther is smaller.
    for state in ["closed", "half_open", "open"] {
        let near = case(&format!("{state}_200")).scene.cloud_mm.len();
        let far = case(&format!("{state}_350")).scene.cloud_mm.len();
        assert!(far < near, "{state}");
    }
}

#[test]
fn masked_points_lie_near_the_centre_except_leaks() {
    for c in shared()
        .iter()
        .filter(|c| c.spec.poor_seg != Some(PoorSeg::Leak))
    {
        let pts = masked_points(&c.scene);
        assert!(!pts.is_empty(), "{}", c.name);
        let far = pts
            .iter()
            .filter(|(p, _)| norm(sub(*p, c.scene.truth.centre_mm)) > 40.0)
            .count();
        // Clean scenes: none. A spoon's or a dilated mask's edge can meet the background where
        // the head is turned (flying pixels between them): a few.
        let clean = c.spec.poor_seg.is_none() && !c.spec.spoon;
        let allowed = if clean { 0 } else { pts.len() / 200 };
        assert!(
            far <= allowed,
            "{}: {far} of {} masked points more than 40 mm from the centre",
            c.name,
            pts.len()
        );
        assert_eq!(
            c.scene.cloud_mm.len(),
            pts.len(),
            "{}: cloud = masked valid pixels",
            c.name
        );
    }
}

#[test]
fn open_mouth_cavity_lies_behind_the_lip_edge() {
    for name in ["open_200", "open_350", "half_open_200"] {
        let s = &case(name).scene;
        let pts = masked_points(s);
        // The lip edge's most forward points (the top and bottom middle of the contour).
        let edge = s
            .truth
            .contour_mm
            .iter()
            .map(|p| height(s, *p))
            .fold(f64::MIN, f64::max);
        let inside: Vec<f64> = pts
            .iter()
            .filter(|(_, k)| matches!(k, Surface::Cavity | Surface::Tongue | Surface::Teeth))
            .map(|(p, _)| height(s, *p) - edge)
            .collect();
        assert!(
            inside.len() > 50,
            "{name}: {} points inside the mouth",
            inside.len()
        );
        // Teeth 2-6 mm, the cavity's rim 4-8 mm and its centre 15-40 mm behind the lip edge;
        // flying pixels and noise bring a few forward.
        assert!(
            quantile(inside.clone(), 0.95) < -1.0,
            "{name}: inside not behind the edge"
        );
        assert!(quantile(inside, 0.5) < -4.0, "{name}");
        let cavity = pts.iter().filter(|(_, k)| *k == Surface::Cavity).count();
        assert!(cavity > 20, "{name}: {cavity} cavity points");
        // The lips are in front of the cavity.
        let lips: Vec<f64> = pts
            .iter()
            .filter(|(_, k)| *k == Surface::Lip)
            .map(|(p, _)| height(s, *p))
            .collect();
        assert!(quantile(lips, 0.5) > -2.0, "{name}");
    }
    // For a wide-open mouth the opening holds a large share of the mask.
    let s = &case("open_200").scene;
    let m = s.truth.synth.as_ref().unwrap().mask;
    assert!(m.interior_px * 4 > m.mask_px, "{m:?}");
}

/// Occupied 1 mm voxels of `points`.
fn voxels(points: impl Iterator<Item = V3>) -> usize {
    points
        .map(|p| p.map(|v| v.floor() as i64))
        .collect::<HashSet<_>>()
        .len()
}

#[test]
fn leaking_masks_reach_the_background() {
    for name in ["closed_leak", "half_open_leak", "open_leak"] {
        let c = case(name);
        let s = &c.scene;
        assert_eq!(s.truth.perturbations, vec!["poor_seg:leak".to_owned()]);
        let pts = masked_points(s);
        let z0 = s.truth.centre_mm[2];
        let far: Vec<V3> = pts
            .iter()
            .filter(|(p, _)| p[2] >= z0 + 400.0)
            .map(|(p, _)| *p)
            .collect();
        assert!(far.len() >= 100, "{name}: {} background points", far.len());
        // After 1 mm voxels the background is comparable to the lips.
        let lip_voxels = voxels(
            pts.iter()
                .filter(|(_, k)| *k == Surface::Lip)
                .map(|(p, _)| *p),
        );
        let bg_voxels = voxels(far.into_iter());
        assert!(
            2 * bg_voxels >= lip_voxels,
            "{name}: {bg_voxels} background vs {lip_voxels} lip voxels"
        );
    }
}

#[test]
fn other_poor_segmentations_change_the_mask_as_named() {
    let eroded = case("half_open_erode");
    let mut clean = eroded.spec.clone();
    clean.poor_seg = None;
    let clean = generate_on(&clean, eroded.seed, 2);
    let count = |s: &Scene| s.mask.data.iter().filter(|&&m| m != 0).count();
    assert!(count(&eroded.scene) < count(&clean));
    assert_eq!(
        eroded.scene.depth, clean.depth,
        "same scene, only the mask differs"
    );
    assert!(eroded
        .scene
        .mask
        .data
        .iter()
        .zip(&clean.mask.data)
        .all(|(e, c)| *e == 0 || *c != 0));
    let dilated = &case("closed_dilate").scene;
    let d = dilated.truth.synth.as_ref().unwrap();
    assert_eq!(
        dilated.truth.perturbations,
        vec!["poor_seg:dilate".to_owned()]
    );
    assert!(
        d.mask.skin_px > 100,
        "a dilated mask takes in skin: {}",
        d.mask.skin_px
    );
}

#[test]
fn spoons_put_points_in_front_of_the_lips() {
    for name in ["closed_spoon", "half_open_spoon", "open_spoon"] {
        let s = &case(name).scene;
        assert_eq!(s.truth.perturbations, vec!["spoon".to_owned()]);
        let pts = masked_points(s);
        let lips: Vec<f64> = pts
            .iter()
            .filter(|(_, k)| *k == Surface::Lip)
            .map(|(p, _)| height(s, *p))
            .collect();
        let front_of_lips = quantile(lips, 0.99);
        let spoon = pts
            .iter()
            .filter(|(p, k)| k.is_spoon() && height(s, *p) > front_of_lips + 1.0)
            .count();
        assert!(
            spoon >= 200,
            "{name}: {spoon} spoon points in front of the lips"
        );
    }
}

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mouthpose-synth-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn write_scene_writes_five_files_that_read_back() {
    let c = case("open_spoon");
    let dir = temp_dir("write");
    write_scene(&dir, &c.scene).unwrap();
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "cloud.ply",
            "depth.png",
            "intrinsics.json",
            "mask.png",
            "truth.json"
        ]
    );
    assert_eq!(
        io::read_depth_png(&dir.join("depth.png")).unwrap(),
        c.scene.depth
    );
    assert_eq!(
        io::read_mask_png(&dir.join("mask.png")).unwrap(),
        c.scene.mask
    );
    assert_eq!(
        io::read_intrinsics(&dir.join("intrinsics.json")).unwrap(),
        c.scene.intrinsics
    );
    assert_eq!(
        io::read_ply(&dir.join("cloud.ply")).unwrap(),
        c.scene.cloud_mm
    );
    let text = std::fs::read_to_string(dir.join("truth.json")).unwrap();
    let truth: Truth = serde_json::from_str(&text).unwrap();
    assert_eq!(truth, c.scene.truth);
    assert_eq!(truth.format, TRUTH_FORMAT);
    // The truth file's nested intrinsics are readable as intrinsics too.
    assert_eq!(
        io::read_intrinsics(&dir.join("truth.json")).unwrap(),
        c.scene.intrinsics
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn truth_needs_only_the_four_core_fields() {
    let text = r#"{"format": "mouthpose-truth/1", "state": "half_open",
                   "centre_mm": [1.0, 2.0, 250.0], "normal": [0.0, 0.0, -1.0]}"#;
    let t: Truth = serde_json::from_str(text).unwrap();
    assert_eq!(t.state, MouthState::HalfOpen);
    assert!(t.perturbations.is_empty() && t.contour_mm.is_empty() && t.synth.is_none());
}

/// The command line as the binary wires it.
#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    synth: SynthArgs,
}

#[test]
fn arguments_have_the_documented_defaults() {
    let cli = Cli::try_parse_from(["synth", "--out", "x"]).unwrap();
    let a = cli.synth;
    assert_eq!(a.count, 4);
    assert_eq!(a.seed, 1);
    assert_eq!(a.states, MouthState::ALL.to_vec());
    assert_eq!(a.perturb, vec![Perturb::None]);
    assert_eq!(a.max_tilt_deg, 35.0);
    assert_eq!(
        a.range_mm,
        RangeMm {
            min_mm: 200.0,
            max_mm: 350.0
        }
    );
    let a = Cli::try_parse_from([
        "synth",
        "--out",
        "x",
        "--states",
        "half-open,closed",
        "--perturb",
        "all",
        "--range-mm",
        "250..300",
    ])
    .unwrap()
    .synth;
    assert_eq!(a.states, vec![MouthState::HalfOpen, MouthState::Closed]);
    assert_eq!(a.cells().len(), 6);
    assert_eq!(
        a.range_mm,
        RangeMm {
            min_mm: 250.0,
            max_mm: 300.0
        }
    );
    assert!(Cli::try_parse_from(["synth", "--out", "x", "--range-mm", "350..200"]).is_err());
    assert!(Cli::try_parse_from(["synth", "--out", "x", "--states", "wide"]).is_err());
    assert!(Cli::try_parse_from(["synth"]).is_err(), "--out is required");
    assert_eq!(
        "300".parse::<RangeMm>().unwrap(),
        RangeMm {
            min_mm: 300.0,
            max_mm: 300.0
        }
    );
}

#[test]
fn run_writes_one_directory_per_scene() {
    let dir = temp_dir("run");
    let out = dir.to_str().unwrap();
    let a = Cli::try_parse_from([
        "synth",
        "--out",
        out,
        "--count",
        "1",
        "--states",
        "open",
        "--perturb",
        "none,spoon,poor-seg",
        "--range-mm",
        "330",
        "--seed",
        "7",
    ])
    .unwrap()
    .synth;
    let dirs = run(&a).unwrap();
    let names: Vec<String> = dirs
        .iter()
        .map(|d| d.file_name().unwrap().to_str().unwrap().to_owned())
        .collect();
    assert_eq!(
        names,
        ["open_none_0000", "open_spoon_0000", "open_poor_seg_0000"]
    );
    for d in &dirs {
        for f in [
            "depth.png",
            "mask.png",
            "intrinsics.json",
            "cloud.ply",
            "truth.json",
        ] {
            assert!(d.join(f).is_file(), "{}/{f}", d.display());
        }
    }
    // The recorded seed regenerates the scene.
    let truth: Truth =
        serde_json::from_str(&std::fs::read_to_string(dirs[1].join("truth.json")).unwrap())
            .unwrap();
    assert_eq!(
        truth.seed,
        Some(scene_seed(7, MouthState::Open, Perturb::Spoon, 0))
    );
    let again = generate(
        &SceneSpec::for_cell(MouthState::Open, Perturb::Spoon, 35.0, [330.0, 330.0]),
        truth.seed.unwrap(),
    );
    assert_eq!(again.truth, truth);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn scene_seeds_differ_between_cells_and_indices() {
    let mut seen = HashSet::new();
    for state in MouthState::ALL {
        for p in [Perturb::None, Perturb::PoorSeg, Perturb::Spoon] {
            for i in 0..50 {
                assert!(seen.insert(scene_seed(1, state, p, i)));
            }
        }
    }
    assert_ne!(
        scene_seed(1, MouthState::Open, Perturb::None, 0),
        scene_seed(2, MouthState::Open, Perturb::None, 0)
    );
}

#[test]
fn states_serialise_as_the_kernel_reads_them() {
    for state in MouthState::ALL {
        let json = serde_json::to_string(&state).unwrap();
        assert_eq!(json, format!("\"{}\"", state.name()));
        let kernel: mouthpose_kernel::MouthState = serde_json::from_str(&json).unwrap();
        assert_eq!(kernel, state.into());
    }
}
