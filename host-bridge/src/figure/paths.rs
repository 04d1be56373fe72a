//! Where `fit --figure PATH` writes each input's PNG.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The figure path of each input of one `fit` run.
///
/// - `PATH` is an existing directory or ends with `/`: `PATH/<name>.png` for each input, where
///   `<name>` is the scene directory's name or the file's name without its extension
///   (`samples/open_none_0000/` -> `PATH/open_none_0000.png`); a name met again in the same run
///   gets `-2`, `-3`, ... so that no figure overwrites another.
/// - Otherwise `PATH` is a file: with one input, `PATH` itself; with several, the input's index
///   (from 0) is added before the extension, as `--export-ply` does (`fig.png` -> `fig-3.png`).
#[derive(Debug, Clone)]
pub struct FigurePaths {
    target: PathBuf,
    dir: bool,
    many: bool,
    seen: HashMap<String, usize>,
}

impl FigurePaths {
    /// Paths for `inputs` inputs under `target`.
    pub fn new(target: &Path, inputs: usize) -> FigurePaths {
        let s = target.as_os_str().to_string_lossy();
        FigurePaths {
            target: target.to_path_buf(),
            dir: target.is_dir() || s.ends_with('/') || s.ends_with(std::path::MAIN_SEPARATOR),
            many: inputs > 1,
            seen: HashMap::new(),
        }
    }

    /// Whether each input gets `<name>.png` inside a directory.
    pub fn is_directory(&self) -> bool {
        self.dir
    }

    /// The figure path of input `index` (from 0), named `input_name` in reports.
    pub fn path_for(&mut self, index: usize, input_name: &str) -> PathBuf {
        if self.dir {
            let stem = stem_of(input_name);
            let n = self.seen.entry(stem.clone()).or_insert(0);
            *n += 1;
            let file = if *n == 1 {
                format!("{stem}.png")
            } else {
                format!("{stem}-{n}.png")
            };
            return self.target.join(file);
        }
        if !self.many {
            return self.target.clone();
        }
        let stem = self
            .target
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let ext = self
            .target
            .extension()
            .map(|e| format!(".{}", e.to_string_lossy()))
            .unwrap_or_default();
        self.target.with_file_name(format!("{stem}-{index}{ext}"))
    }
}

/// `samples/open_none_0000/` -> `open_none_0000`, `x/cloud.ply` -> `cloud`.
fn stem_of(input_name: &str) -> String {
    let p = Path::new(input_name.trim_end_matches(['/', std::path::MAIN_SEPARATOR]));
    let known = p
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("ply") || e.eq_ignore_ascii_case("png"));
    let s = if known { p.file_stem() } else { p.file_name() };
    match s.map(|s| s.to_string_lossy().into_owned()) {
        Some(s) if !s.is_empty() && s != "." && s != ".." => s,
        _ => "input".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_directory_gets_one_named_png_per_input_without_overwriting() {
        let mut p = FigurePaths::new(Path::new("figs/"), 3);
        assert!(p.is_directory());
        assert_eq!(
            p.path_for(0, "samples/open_none_0000/"),
            Path::new("figs/open_none_0000.png")
        );
        assert_eq!(p.path_for(1, "a/cloud.ply"), Path::new("figs/cloud.png"));
        assert_eq!(p.path_for(2, "b/cloud.ply"), Path::new("figs/cloud-2.png"));
        assert_eq!(p.path_for(3, ".."), Path::new("figs/input.png"));
    }

    #[test]
    fn a_file_is_used_as_is_for_one_input_and_numbered_for_several() {
        let mut one = FigurePaths::new(Path::new("out/fig.png"), 1);
        assert!(!one.is_directory());
        assert_eq!(one.path_for(0, "x"), Path::new("out/fig.png"));
        let mut many = FigurePaths::new(Path::new("out/fig.png"), 2);
        assert_eq!(many.path_for(1, "x"), Path::new("out/fig-1.png"));
    }
}
