//! Pinhole deprojection (paper Eq. 1) in `f64`: `z = depth * unit`, `x = z (u - ppx) / fx`,
//! `y = z (v - ppy) / fy`; millimetres, camera frame (x right, y down, z forward).

/// Pinhole intrinsics in `f64`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    /// Focal length along x, pixels.
    pub fx_px: f64,
    /// Focal length along y, pixels.
    pub fy_px: f64,
    /// Principal point x, pixels.
    pub ppx_px: f64,
    /// Principal point y, pixels.
    pub ppy_px: f64,
    /// Millimetres per depth count.
    pub depth_unit_mm: f64,
}

impl Pinhole {
    /// Deprojects pixel (`u`, `v`) at depth `z_mm`.
    pub fn deproject_mm(&self, u_px: f64, v_px: f64, z_mm: f64) -> [f64; 3] {
        [
            z_mm * (u_px - self.ppx_px) / self.fx_px,
            z_mm * (v_px - self.ppy_px) / self.fy_px,
            z_mm,
        ]
    }

    /// Deprojects pixel (`u`, `v`) with a raw depth count.
    pub fn deproject_count(&self, u_px: f64, v_px: f64, count: u16) -> [f64; 3] {
        self.deproject_mm(u_px, v_px, f64::from(count) * self.depth_unit_mm)
    }

    /// Deprojects one image row: every pixel with a nonzero mask byte and a nonzero depth
    /// count, in column order, as `(u, point)`.
    pub fn deproject_row(&self, row: u32, depth: &[u16], mask: &[u8]) -> Vec<(usize, [f64; 3])> {
        depth
            .iter()
            .zip(mask)
            .enumerate()
            .filter(|(_, (&d, &m))| d != 0 && m != 0)
            .map(|(u, (&d, _))| (u, self.deproject_count(u as f64, f64::from(row), d)))
            .collect()
    }

    /// Projects a camera-frame point back to pixel coordinates (for round-trip checks).
    pub fn project(&self, p_mm: [f64; 3]) -> [f64; 2] {
        [
            self.fx_px * p_mm[0] / p_mm[2] + self.ppx_px,
            self.fy_px * p_mm[1] / p_mm[2] + self.ppy_px,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const K: Pinhole = Pinhole {
        fx_px: 400.0,
        fy_px: 500.0,
        ppx_px: 320.0,
        ppy_px: 240.0,
        depth_unit_mm: 0.1,
    };

    #[test]
    fn closed_form_pixels() {
        assert_eq!(K.deproject_mm(320.0, 240.0, 300.0), [0.0, 0.0, 300.0]);
        // 80 px right of the centre at fx = 400 is a slope of 0.2: x = 0.2 z.
        assert_eq!(K.deproject_mm(400.0, 240.0, 300.0), [60.0, 0.0, 300.0]);
        // 100 px above the centre at fy = 500: y = -0.2 z.
        assert_eq!(K.deproject_mm(320.0, 140.0, 250.0), [0.0, -50.0, 250.0]);
        let p = K.deproject_count(320.0, 240.0, 3000);
        assert!((p[2] - 300.0).abs() < 1e-12);
    }

    #[test]
    fn project_inverts_deproject() {
        let uv = K.project(K.deproject_mm(17.0, 401.0, 333.0));
        assert!((uv[0] - 17.0).abs() < 1e-12 && (uv[1] - 401.0).abs() < 1e-12);
    }

    #[test]
    fn row_skips_zero_depth_and_zero_mask() {
        let got = K.deproject_row(240, &[0, 1000, 2000, 3000], &[1, 0, 7, 255]);
        let us: Vec<usize> = got.iter().map(|g| g.0).collect();
        assert_eq!(us, vec![2, 3]);
        assert!((got[0].1[2] - 200.0).abs() < 1e-12);
        assert!((got[1].1[0] - 300.0 * (3.0 - 320.0) / 400.0).abs() < 1e-9);
    }
}
