//! `--export-ply`: the cloud and the fitted geometry as one coloured PLY for CloudCompare or
//! MeshLab: the input cloud red, the skin ring around the mask that the robust mode checks the
//! lips against cyan (depth frames), the traced contour magenta, the fitted ellipse/circle (or
//! the quadric patch) blue, the posture arrow (20 mm from the centre along the normal) green.

use std::path::Path;

use mouthpose_kernel::estimate::Model;
use mouthpose_kernel::Estimate;

use crate::io::{self, PlyFormat};

const RED: [u8; 3] = [220, 40, 40];
const BLUE: [u8; 3] = [40, 80, 230];
const GREEN: [u8; 3] = [30, 190, 60];
const MAGENTA: [u8; 3] = [200, 40, 200];
/// The skin ring's colour.
pub const CYAN: [u8; 3] = [40, 200, 220];
/// Length of the drawn posture arrow, mm.
pub const ARROW_MM: f32 = 20.0;

/// Points and colours of the fitted model, the contour and the posture arrow.
pub fn geometry(e: &Estimate, contour: &[[f32; 3]]) -> (Vec<[f32; 3]>, Vec<[u8; 3]>) {
    let mut pts = Vec::new();
    let mut col = Vec::new();
    for p in contour {
        pts.push(*p);
        col.push(MAGENTA);
    }
    match &e.model {
        Model::Ellipse(c) | Model::Circle(c) => {
            for k in 0..360 {
                pts.push(c.point_at((k as f32).to_radians()));
                col.push(BLUE);
            }
        }
        Model::Quadric(q) => {
            let l = q.frame.to_local(e.pose.centre_mm);
            for i in -20..=20 {
                for j in -8..=8 {
                    let (u, v) = (l[0] + i as f32, l[1] + j as f32);
                    pts.push(q.point_at(u, v));
                    col.push(BLUE);
                }
            }
        }
    }
    let (c, n) = (e.pose.centre_mm, e.pose.normal);
    for k in 0..=200 {
        let t = ARROW_MM * k as f32 / 200.0;
        pts.push([c[0] + n[0] * t, c[1] + n[1] * t, c[2] + n[2] * t]);
        col.push(GREEN);
    }
    (pts, col)
}

/// Writes the cloud, the skin ring (`skin`, empty for none) and the fitted geometry to `path`
/// (binary PLY).
pub fn write(
    path: &Path,
    cloud: &[[f32; 3]],
    skin: &[[f32; 3]],
    e: &Estimate,
    contour: &[[f32; 3]],
) -> io::Result<()> {
    let (g, gc) = geometry(e, contour);
    let finite = |p: &&[f32; 3]| p.iter().all(|v| v.is_finite());
    let mut pts: Vec<[f32; 3]> = cloud.iter().filter(finite).copied().collect();
    let mut col = vec![RED; pts.len()];
    let n_cloud = pts.len();
    pts.extend(skin.iter().filter(finite));
    col.resize(n_cloud + (pts.len() - n_cloud), CYAN);
    pts.extend(g);
    col.extend(gc);
    io::write_ply_colored(path, &pts, &col, PlyFormat::BinaryLittleEndian)
}
