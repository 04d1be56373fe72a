//! The one error type of the file readers and writers.
//!
//! Every message starts with the file's path, then says what went wrong, so that a message
//! printed on its own (by the binary, or in a test log) is enough to find and fix the file:
//! `samples/x.ply: truncated binary body: expected 4096 vertices, got 1201`.
//!
//! The operating system's or `serde_json`'s own error is part of that message and is not
//! also returned by [`std::error::Error::source`]: a reporter that prints the whole chain
//! (`anyhow`'s `{:#}`) would otherwise print it twice. [`IoError::os_error`] gives it back.

use std::path::{Path, PathBuf};

use mouthpose_kernel::ConfigError;

/// Why a file could not be read or written. Every variant carries the path of the file concerned.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IoError {
    /// The file could not be opened for reading (missing, a directory, no permission, ...).
    #[error("{}: cannot open: {os}", path.display())]
    Open {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        os: std::io::Error,
    },
    /// Reading an opened file failed for a reason other than its contents.
    #[error("{}: read failed: {os}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        os: std::io::Error,
    },
    /// The file could not be created (or truncated) for writing.
    #[error("{}: cannot create: {os}", path.display())]
    Create {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        os: std::io::Error,
    },
    /// Writing to a created file failed (disk full, ...).
    #[error("{}: write failed: {os}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        os: std::io::Error,
    },
    /// The PLY header or body is malformed, truncated or lacks what is needed.
    #[error("{}: {problem}", path.display())]
    Ply {
        /// The file.
        path: PathBuf,
        /// What is wrong, with the header line or element index where known.
        problem: String,
    },
    /// The PNG could not be decoded or encoded.
    #[error("{}: PNG: {problem}", path.display())]
    Png {
        /// The file.
        path: PathBuf,
        /// The decoder's or encoder's description of the problem.
        problem: String,
    },
    /// The JSON is not well formed, or a required field is missing or has the wrong type.
    #[error("{}: JSON: {json}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// What `serde_json` said (with line and column where it knows them).
        json: serde_json::Error,
    },
    /// Sizes that must agree do not: depth and mask images of different sizes, a pixel buffer
    /// whose length is not width x height, colours and points of different counts.
    #[error("{}: {problem}", path.display())]
    Shape {
        /// The file (the first of the two files when two disagree; the message names both).
        path: PathBuf,
        /// Both sizes, and the other file where there is one.
        problem: String,
    },
    /// The file is valid but not in a form this program accepts (an 8-bit or colour depth image,
    /// an image width that does not fit the intrinsics' `u16`, ...).
    #[error("{}: {problem}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What was expected and what was found.
        problem: String,
    },
    /// Intrinsics that parsed but cannot deproject (zero or negative focal length, ...).
    #[error("{}: invalid intrinsics: {reason}", path.display())]
    Config {
        /// The file.
        path: PathBuf,
        /// The kernel's reason, from [`mouthpose_kernel::camera::Intrinsics::validate`].
        reason: ConfigError,
    },
}

impl IoError {
    /// The file the error is about (for a depth/mask size mismatch, the depth file).
    #[must_use]
    pub fn path(&self) -> &Path {
        match self {
            IoError::Open { path, .. }
            | IoError::Read { path, .. }
            | IoError::Create { path, .. }
            | IoError::Write { path, .. }
            | IoError::Ply { path, .. }
            | IoError::Png { path, .. }
            | IoError::Json { path, .. }
            | IoError::Shape { path, .. }
            | IoError::Format { path, .. }
            | IoError::Config { path, .. } => path,
        }
    }

    /// The operating system's error behind an open, read, create or write failure.
    #[must_use]
    pub fn os_error(&self) -> Option<&std::io::Error> {
        match self {
            IoError::Open { os, .. }
            | IoError::Read { os, .. }
            | IoError::Create { os, .. }
            | IoError::Write { os, .. } => Some(os),
            _ => None,
        }
    }

    pub(crate) fn open(path: &Path, os: std::io::Error) -> Self {
        IoError::Open {
            path: path.to_path_buf(),
            os,
        }
    }

    pub(crate) fn read(path: &Path, os: std::io::Error) -> Self {
        IoError::Read {
            path: path.to_path_buf(),
            os,
        }
    }

    pub(crate) fn create(path: &Path, os: std::io::Error) -> Self {
        IoError::Create {
            path: path.to_path_buf(),
            os,
        }
    }

    pub(crate) fn write(path: &Path, os: std::io::Error) -> Self {
        IoError::Write {
            path: path.to_path_buf(),
            os,
        }
    }

    pub(crate) fn ply(path: &Path, problem: impl Into<String>) -> Self {
        IoError::Ply {
            path: path.to_path_buf(),
            problem: problem.into(),
        }
    }

    pub(crate) fn png(path: &Path, problem: impl Into<String>) -> Self {
        IoError::Png {
            path: path.to_path_buf(),
            problem: problem.into(),
        }
    }

    pub(crate) fn shape(path: &Path, problem: impl Into<String>) -> Self {
        IoError::Shape {
            path: path.to_path_buf(),
            problem: problem.into(),
        }
    }

    pub(crate) fn format(path: &Path, problem: impl Into<String>) -> Self {
        IoError::Format {
            path: path.to_path_buf(),
            problem: problem.into(),
        }
    }
}

/// Result of every reader and writer in [`crate::io`].
pub type Result<T> = std::result::Result<T, IoError>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_message_starts_with_the_path() {
        let p = Path::new("samples/x.ply");
        let errors = [
            IoError::open(p, std::io::Error::from(std::io::ErrorKind::NotFound)),
            IoError::ply(p, "truncated binary body: expected 4096 vertices, got 1201"),
            IoError::shape(p, "3 points but 2 colours"),
            IoError::Config {
                path: p.to_path_buf(),
                reason: ConfigError::FocalLength,
            },
        ];
        for e in &errors {
            let msg = e.to_string();
            assert!(msg.starts_with("samples/x.ply: "), "{msg}");
            assert_eq!(e.path(), p);
        }
        assert_eq!(
            errors[1].to_string(),
            "samples/x.ply: truncated binary body: expected 4096 vertices, got 1201"
        );
        assert!(errors[3].to_string().contains("focal length"));
    }

    #[test]
    fn os_errors_are_in_the_message_once_and_kept() {
        let e = IoError::read(Path::new("a"), std::io::Error::other("disk on fire"));
        assert_eq!(
            e.os_error().map(ToString::to_string).as_deref(),
            Some("disk on fire")
        );
        // Not the source as well: anyhow's `{:#}` would print "disk on fire" twice.
        assert!(std::error::Error::source(&e).is_none());
        let chained = format!("{:#}", anyhow::Error::new(e));
        assert_eq!(chained, "a: read failed: disk on fire");
        let json = serde_json::from_str::<u32>("\"x\"").unwrap_err();
        let e = IoError::Json {
            path: PathBuf::from("k.json"),
            json,
        };
        let chained = format!("{:#}", anyhow::Error::new(e));
        assert_eq!(chained.matches("invalid type").count(), 1, "{chained}");
    }
}
