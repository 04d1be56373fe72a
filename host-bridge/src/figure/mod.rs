//! PNG figures, drawn with plotters into an RGB buffer and written with
//! [`crate::io::write_rgb_png`]:
//! - [`fit`]: `mouthpose fit --figure`: the cloud (red), the fitted quadric, ellipse or circle
//!   (blue), the traced contour (magenta) and the posture arrow (green) in an oblique 3-D view,
//!   the camera's front view and a side view (the paper's Figures 8-10);
//! - [`eval_plots`]: `eval`'s angle error against head tilt and the error CDF.
//!
//! Text needs a TrueType font file (`fonts-dejavu-core` on Debian, or the file `MOUTHPOSE_FONT`
//! names); it is rasterised in-process, so no fontconfig or FreeType is linked. [`check_font`]
//! reports a missing font as one clear error instead of failing half-way through a figure.

mod canvas;
pub mod eval_plots;
pub mod fit;
mod paths;
mod view;

pub use canvas::{check_font, FONT_CANDIDATES, FONT_ENV};
pub use eval_plots::{error_cdf, error_vs_tilt, Series};
pub use fit::{write_fit, FitFigure, Outcome, TruthOverlay};
pub use paths::FigurePaths;
