//! The one error type of the library.
//!
//! Errors carry their context as data (the path, the limit, the counts) so the
//! binary can print a chain and choose an exit code; nothing here prints.

use std::path::PathBuf;

/// Everything that can go wrong in bumpbake's library.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An I/O error on a named file.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A file that could not be decoded as an image.
    #[error("{}: cannot decode image: {source}", path.display())]
    Decode {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
    /// A file that could not be decoded as OpenEXR.
    #[error("{}: cannot decode OpenEXR: {source}", path.display())]
    Exr {
        path: PathBuf,
        #[source]
        source: exr::error::Error,
    },
    /// A file that could not be encoded.
    #[error("{}: cannot encode image: {source}", path.display())]
    Encode {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
    /// An image larger than the decode limit; refused before any pixel buffer is allocated.
    #[error(
        "{}: image is {width} x {height} = {} pixels, above the limit of {limit} pixels (raise it with --max-pixels)",
        path.display(), width.saturating_mul(*height)
    )]
    TooLarge {
        path: PathBuf,
        width: u64,
        height: u64,
        limit: u64,
    },
    /// A file whose content bumpbake understands but cannot use (wrong channels, empty image, ...).
    #[error("{}: {reason}", path.display())]
    Unsupported { path: PathBuf, reason: String },
    /// An output extension bumpbake does not write.
    #[error("{}: unsupported output format (use .png, .tif/.tiff or .exr)", path.display())]
    UnsupportedOutput { path: PathBuf },
    /// The output path names the input file.
    #[error("{}: output would overwrite the input", path.display())]
    OutputIsInput { path: PathBuf },
    /// An invalid option value or combination.
    #[error("invalid option: {0}")]
    InvalidOption(String),
    /// Texels without a direction (zero or non-finite vectors) found while decoding a normal map.
    #[error(
        "{}: {count} texel(s) have no direction (zero or non-finite vector), first at {}; \
         use --on-degenerate flat to replace them with +Z",
        path.display(), format_coords(first)
    )]
    Degenerate {
        path: PathBuf,
        count: u64,
        first: Vec<(usize, usize)>,
    },
    /// Float texels with a component outside [-1, 1] (beyond rounding), found while reading a
    /// normal map.
    #[error(
        "{}: {count} texel(s) have a component outside [-1, 1], first at {}; \
         use --renormalize to accept them and store their directions",
        path.display(), format_coords(first)
    )]
    OutOfRange {
        path: PathBuf,
        count: u64,
        first: Vec<(usize, usize)>,
    },
}

/// Texel coordinates as "(x 3, y 4), (x 5, y 0)", the form every message uses.
pub fn format_coords(coords: &[(usize, usize)]) -> String {
    coords
        .iter()
        .map(|(x, y)| format!("(x {x}, y {y})"))
        .collect::<Vec<_>>()
        .join(", ")
}

impl Error {
    /// Attributes an error that does not name a file to `path`: a problem found in a file's
    /// content reads "path: problem". Errors that already name their file are kept.
    pub fn with_path(self, path: impl Into<PathBuf>) -> Error {
        match self {
            Error::InvalidOption(reason) => Error::Unsupported {
                path: path.into(),
                reason,
            },
            other => other,
        }
    }
}

/// The library's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
