//! Inputs from globs, outputs from patterns.
//!
//! A glob such as `textures/**/*_h.png` is split at its first component holding a wildcard: the
//! part before is the glob's root (`textures`), and each match is known by its path relative to
//! that root (`rock/granite_h.png`). An output pattern names outputs from that relative path:
//!
//! | placeholder | value for `textures/rock/granite_h.png` matched by `textures/**/*_h.png` |
//! |---|---|
//! | `{stem}` | `granite_h` (the file name without its last extension) |
//! | `{name}` | `granite_h.png` (the file name) |
//! | `{ext}`  | `png` (the last extension, without the dot; empty if none) |
//! | `{dir}`  | `rock` (the folder relative to the root; `.` for a file in the root) |
//!
//! so `baked/{dir}/{stem}_n.png` gives `baked/rock/granite_h_n.png`. A plain path (no wildcard)
//! is its own only match, with its folder as the root: `{dir}` is `.` for it.

use std::ffi::{OsStr, OsString};
use std::path::{Component, Path, PathBuf};

use crate::error::{Error, Result};

/// The most files one glob may match unless raised: a mistyped `**` over a whole disk is refused
/// rather than planned.
pub const DEFAULT_MAX_FILES: usize = 100_000;

/// One input file: its path, and its path relative to the root of the glob that matched it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct InputMatch {
    /// The file, as `base` joined with the match.
    pub path: PathBuf,
    /// The file relative to its glob's root (for a plain path: its file name).
    pub relative: PathBuf,
}

fn has_wildcard(s: &str) -> bool {
    s.contains(['*', '?', '['])
}

/// `path` with `.` components removed and each `..` cancelling the component before it, without
/// touching the filesystem. Leading `..` of a relative path stay (they point above it).
pub fn normalize(path: &Path) -> PathBuf {
    let mut out: Vec<Component> = Vec::new();
    for component in path.components() {
        match component {
            Component::CurDir => {}
            Component::ParentDir => match out.last() {
                Some(Component::Normal(_)) => {
                    out.pop();
                }
                Some(Component::RootDir) | Some(Component::Prefix(_)) => {}
                _ => out.push(component),
            },
            other => out.push(other),
        }
    }
    if out.is_empty() {
        return PathBuf::from(".");
    }
    out.iter().collect()
}

/// `rel` under `base`, without a leading `./` when `base` is the current folder (so reports show
/// `baked/a.png`, as it was written, not `./baked/a.png`).
pub fn join(base: &Path, rel: &Path) -> PathBuf {
    if base == Path::new(".") || base.as_os_str().is_empty() {
        rel.to_owned()
    } else {
        base.join(rel)
    }
}

/// `path` relative to `root` when inside it (else absolute), with `/` separators: the name a
/// state file records and a shard hashes, the same on every machine and in every checkout folder.
pub fn portable_name(path: &Path, root: &Path) -> String {
    let path = absolute(path);
    let rel = path.strip_prefix(absolute(root)).unwrap_or(&path);
    rel.components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect::<Vec<_>>()
        .join("/")
}

/// `path` made absolute (against the current folder) and normalized ([`normalize`]), without
/// following links: for comparing paths spelled differently (`./a` and `a`).
pub fn absolute(path: &Path) -> PathBuf {
    normalize(&std::path::absolute(path).unwrap_or_else(|_| path.to_owned()))
}

/// The files `pattern` names, relative to `base` (an absolute pattern ignores `base`), sorted
/// by path so every run plans them in the same order. A plain path must name an existing file;
/// a glob must match at least one file and at most `max_files`. Directories are never inputs.
/// `origin` names the job in messages.
pub fn expand_inputs(
    pattern: &str,
    base: &Path,
    max_files: usize,
    origin: &str,
) -> Result<Vec<InputMatch>> {
    let fail = |reason: String| Error::Plan(format!("{origin}: input `{pattern}`: {reason}"));
    if pattern.is_empty() {
        return Err(fail("is empty".into()));
    }
    if !has_wildcard(pattern) {
        let path = join(base, Path::new(pattern));
        if !path.is_file() {
            let why = if path.exists() {
                "is not a file"
            } else {
                "no such file"
            };
            return Err(fail(format!("{} ({why})", path.display())));
        }
        let name = path
            .file_name()
            .ok_or_else(|| fail("has no file name".into()))?;
        let relative = PathBuf::from(name);
        return Ok(vec![InputMatch { path, relative }]);
    }
    // The glob's root: the components before the first one holding a wildcard.
    let mut root = PathBuf::new();
    for component in Path::new(pattern).components() {
        if has_wildcard(&component.as_os_str().to_string_lossy()) {
            break;
        }
        root.push(component);
    }
    let base_text = base.to_str().ok_or_else(|| {
        fail(format!(
            "the folder {} is not valid UTF-8, which globs need",
            base.display()
        ))
    })?;
    let full = if Path::new(pattern).is_absolute() {
        pattern.to_owned()
    } else {
        // The base is taken literally: a `[` in a folder name is not a wildcard.
        format!(
            "{}{}{pattern}",
            glob::Pattern::escape(base_text),
            std::path::MAIN_SEPARATOR
        )
    };
    let root = normalize(&base.join(root));
    let entries = glob::glob(&full).map_err(|e| fail(format!("not a valid glob: {e}")))?;
    let mut matches = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| fail(format!("cannot read {}", e.path().display())))?;
        if !path.is_file() {
            continue;
        }
        if matches.len() == max_files {
            return Err(fail(format!(
                "matches more than {max_files} files (raise `max-files` if that is meant)"
            )));
        }
        let normalized = normalize(&path);
        // A root of `.` (a glob whose first component has a wildcard, relative to the current
        // folder) is above every relative match, though it is no component of one.
        let relative = if root == Path::new(".") && normalized.is_relative() {
            normalized
        } else {
            normalized
                .strip_prefix(&root)
                .map(Path::to_owned)
                .map_err(|_| fail(format!("{} is outside the glob's root", path.display())))?
        };
        matches.push(InputMatch { path, relative });
    }
    if matches.is_empty() {
        return Err(fail(format!(
            "matches no file (looked in {})",
            root.display()
        )));
    }
    matches.sort_by(|a, b| a.path.cmp(&b.path));
    // `**` follows links to folders, so a link back up (`self -> .`) reaches the same file by
    // ever longer paths: each file is an input once, under its shortest path (ties: the first
    // in sorted order), so its name is the one in the tree without the link.
    let real = |m: &InputMatch| std::fs::canonicalize(&m.path).unwrap_or_else(|_| m.path.clone());
    let depth = |p: &Path| p.components().count();
    let mut shortest: std::collections::HashMap<PathBuf, &Path> = std::collections::HashMap::new();
    for m in &matches {
        let kept = shortest.entry(real(m)).or_insert(&m.path);
        if depth(&m.path) < depth(kept) {
            *kept = &m.path;
        }
    }
    let keep: std::collections::HashSet<PathBuf> =
        shortest.values().map(|p| p.to_path_buf()).collect();
    matches.retain(|m| keep.contains(&m.path));
    Ok(matches)
}

#[derive(Clone, Debug, PartialEq, Eq)]
enum Piece {
    Text(String),
    Stem,
    Name,
    Ext,
    Dir,
}

/// An output name pattern: text with `{stem}`, `{name}`, `{ext}` and `{dir}` (module docs);
/// `{{` and `}}` stand for literal braces.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OutputPattern {
    text: String,
    pieces: Vec<Piece>,
}

impl OutputPattern {
    /// Parses `text`; an unknown placeholder or an unmatched brace is an error.
    pub fn parse(text: &str) -> std::result::Result<OutputPattern, String> {
        let mut pieces = Vec::new();
        let mut literal = String::new();
        let mut chars = text.chars().peekable();
        while let Some(c) = chars.next() {
            match c {
                '{' if chars.peek() == Some(&'{') => {
                    chars.next();
                    literal.push('{');
                }
                '}' if chars.peek() == Some(&'}') => {
                    chars.next();
                    literal.push('}');
                }
                '{' => {
                    let mut name = String::new();
                    let mut closed = false;
                    for c in chars.by_ref() {
                        if c == '}' {
                            closed = true;
                            break;
                        }
                        name.push(c);
                    }
                    if !closed {
                        return Err(format!("`{text}`: unmatched {{ (write {{{{ for a brace)"));
                    }
                    let piece = match name.as_str() {
                        "stem" => Piece::Stem,
                        "name" => Piece::Name,
                        "ext" => Piece::Ext,
                        "dir" => Piece::Dir,
                        _ => {
                            return Err(format!(
                                "`{text}`: unknown placeholder {{{name}}} (use {{stem}}, {{name}}, {{ext}} or {{dir}})"
                            ))
                        }
                    };
                    if !literal.is_empty() {
                        pieces.push(Piece::Text(std::mem::take(&mut literal)));
                    }
                    pieces.push(piece);
                }
                '}' => return Err(format!("`{text}`: unmatched }} (write }}}} for a brace)")),
                c => literal.push(c),
            }
        }
        if !literal.is_empty() {
            pieces.push(Piece::Text(literal));
        }
        if pieces.is_empty() {
            return Err("the output pattern is empty".into());
        }
        Ok(OutputPattern {
            text: text.to_owned(),
            pieces,
        })
    }

    /// True when the pattern has a placeholder, so it names a different file per input.
    pub fn has_placeholders(&self) -> bool {
        self.pieces.iter().any(|p| !matches!(p, Piece::Text(_)))
    }

    /// The pattern as written.
    pub fn as_str(&self) -> &str {
        &self.text
    }

    /// The output named for `input` (relative as the pattern is), normalized ([`normalize`]).
    pub fn expand(&self, input: &InputMatch) -> PathBuf {
        let rel = &input.relative;
        let name = rel.file_name().unwrap_or_default();
        let stem = rel.file_stem().unwrap_or_default();
        let ext = rel.extension().unwrap_or_default();
        let dir = match rel.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.as_os_str(),
            _ => OsStr::new("."),
        };
        let mut out = OsString::new();
        for piece in &self.pieces {
            match piece {
                Piece::Text(t) => out.push(t),
                Piece::Stem => out.push(stem),
                Piece::Name => out.push(name),
                Piece::Ext => out.push(ext),
                Piece::Dir => out.push(dir),
            }
        }
        normalize(Path::new(&out))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input(rel: &str) -> InputMatch {
        InputMatch {
            path: PathBuf::from("root").join(rel),
            relative: PathBuf::from(rel),
        }
    }

    #[test]
    fn placeholders_name_outputs_as_documented() {
        let p = OutputPattern::parse("baked/{dir}/{stem}_n.{ext}").unwrap();
        assert_eq!(
            p.expand(&input("rock/granite_h.png")),
            Path::new("baked/rock/granite_h_n.png")
        );
        // A file in the glob's root: {dir} is ".", which normalizes away.
        assert_eq!(p.expand(&input("a.png")), Path::new("baked/a_n.png"));
        let p = OutputPattern::parse("{{{name}}}").unwrap();
        assert_eq!(p.expand(&input("x.tif")), Path::new("{x.tif}"));
        assert!(!OutputPattern::parse("fixed.png")
            .unwrap()
            .has_placeholders());
    }

    #[test]
    fn bad_patterns_are_refused_with_the_reason() {
        assert!(OutputPattern::parse("{steam}.png")
            .unwrap_err()
            .contains("unknown placeholder {steam}"));
        assert!(OutputPattern::parse("a}.png")
            .unwrap_err()
            .contains("unmatched"));
        assert!(OutputPattern::parse("").is_err());
        assert!(OutputPattern::parse("o/{stem")
            .unwrap_err()
            .contains("unmatched {"));
    }

    #[test]
    fn normalize_is_lexical() {
        assert_eq!(normalize(Path::new("a/./b/../c")), Path::new("a/c"));
        assert_eq!(normalize(Path::new("../a/..")), Path::new(".."));
        assert_eq!(normalize(Path::new("/../a")), Path::new("/a"));
        assert_eq!(normalize(Path::new("a/..")), Path::new("."));
    }

    #[test]
    fn globs_expand_sorted_relative_to_their_root() {
        let dir = tempfile::tempdir().unwrap();
        let base = dir.path();
        std::fs::create_dir_all(base.join("t/b")).unwrap();
        std::fs::create_dir_all(base.join("t/a.png")).unwrap(); // a directory: never an input
        for f in ["t/z_h.png", "t/b/y_h.png", "t/c_h.png", "t/notes.txt"] {
            std::fs::write(base.join(f), b"x").unwrap();
        }
        let found = expand_inputs("t/**/*.png", base, 10, "job 1").unwrap();
        let rel: Vec<_> = found.iter().map(|m| m.relative.clone()).collect();
        assert_eq!(
            rel,
            [
                PathBuf::from("b/y_h.png"),
                PathBuf::from("c_h.png"),
                PathBuf::from("z_h.png")
            ]
        );
        let err = expand_inputs("t/*.exr", base, 10, "job 1").unwrap_err();
        assert!(err
            .to_string()
            .contains("job 1: input `t/*.exr`: matches no file"));
        let err = expand_inputs("t/**/*.png", base, 2, "job 1").unwrap_err();
        assert!(err.to_string().contains("matches more than 2 files"));
        let err = expand_inputs("t/missing.png", base, 2, "job 1").unwrap_err();
        assert!(err.to_string().contains("no such file"));
        let one = expand_inputs("t/c_h.png", base, 2, "job 1").unwrap();
        assert_eq!(one[0].relative, Path::new("c_h.png"));
    }
}
