//! Bounded reads and safe writes of the pipeline's files (descriptions, gait libraries, logs,
//! plots, summaries).
//!
//! - Reads check the size before reading a file whole ([`read_text`]): a file larger than its
//!   kind's limit is an error naming the limit, never gigabytes in memory.
//! - Writes replace only regular files ([`check_output`]): a device (`/dev/null`, `/dev/full`), a
//!   directory, a FIFO or a socket given as an output is refused before any work is done,
//!   and an atomic write ([`write_atomic`]) never renames a regular file over one of them.

use std::io::Write;
use std::path::Path;

/// Largest robot description (URDF, MJCF) read (bytes).
pub const MAX_DESCRIPTION_BYTES: u64 = 4 << 20;
/// Largest gait library read (bytes).
pub const MAX_LIBRARY_BYTES: u64 = 64 << 20;
/// Deepest element nesting accepted in an XML description (the parsers recurse per level).
pub const MAX_XML_DEPTH: usize = 64;

/// Largest log read whole (`amber log info`; bytes).
pub const MAX_LOG_BYTES: u64 = 2 << 30;

/// The bytes of `path`, refused when it is not a regular file or larger than `limit` bytes.
pub fn read_bytes(path: &Path, limit: u64, what: &str) -> Result<Vec<u8>, String> {
    let p = path.display();
    let meta = std::fs::metadata(path).map_err(|e| format!("{what} {p}: {e}"))?;
    if !meta.is_file() {
        return Err(format!("{what} {p}: not a regular file"));
    }
    if meta.len() > limit {
        return Err(format!("{what} {p}: {} bytes, more than the limit of {limit} bytes", meta.len()));
    }
    let bytes = std::fs::read(path).map_err(|e| format!("{what} {p}: {e}"))?;
    // The file may have grown between the two calls.
    if bytes.len() as u64 > limit {
        return Err(format!("{what} {p}: more than the limit of {limit} bytes"));
    }
    Ok(bytes)
}

/// The text of `path`, refused when it is not a regular file or larger than `limit` bytes.
pub fn read_text(path: &Path, limit: u64, what: &str) -> Result<String, String> {
    let bytes = read_bytes(path, limit, what)?;
    String::from_utf8(bytes).map_err(|e| format!("{what} {}: not UTF-8 ({e})", path.display()))
}

/// The deepest element nesting of an XML text, counted on the raw text (start tags minus end
/// tags; comments, processing instructions, declarations and CDATA skipped), so that it can be
/// checked before a recursive parser sees the text. Stops counting at `limit + 1`.
pub fn xml_depth(text: &str, limit: usize) -> usize {
    let b = text.as_bytes();
    let (mut depth, mut max, mut i) = (0usize, 0usize, 0usize);
    let skip_to = |from: usize, pat: &[u8]| -> usize {
        b[from..].windows(pat.len()).position(|w| w == pat).map(|k| from + k + pat.len()).unwrap_or(b.len())
    };
    while i < b.len() {
        if b[i] != b'<' {
            i += 1;
            continue;
        }
        let rest = &b[i..];
        if rest.starts_with(b"<!--") {
            i = skip_to(i + 4, b"-->");
        } else if rest.starts_with(b"<![CDATA[") {
            i = skip_to(i + 9, b"]]>");
        } else if rest.starts_with(b"<?") || rest.starts_with(b"<!") {
            i = skip_to(i + 2, b">");
        } else if rest.starts_with(b"</") {
            depth = depth.saturating_sub(1);
            i = skip_to(i + 2, b">");
        } else {
            let end = skip_to(i + 1, b">");
            let self_closing = end >= 2 && b[end - 2] == b'/';
            if !self_closing {
                depth += 1;
                max = max.max(depth);
                if max > limit {
                    return max;
                }
            }
            i = end;
        }
    }
    max
}

/// Refuse XML nested deeper than [`MAX_XML_DEPTH`].
pub fn check_xml_depth(text: &str, what: &str) -> Result<(), String> {
    let d = xml_depth(text, MAX_XML_DEPTH);
    if d > MAX_XML_DEPTH {
        return Err(format!("{what}: XML nested more than {MAX_XML_DEPTH} levels deep (the limit)"));
    }
    Ok(())
}

/// Check that `path` can be an output: missing, or a regular file; its directory exists (or
/// can be made) and is a directory. Call it for every output before the long work starts.
pub fn check_output(path: &Path) -> Result<(), String> {
    let p = path.display();
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => match std::fs::metadata(path) {
            Ok(t) if t.is_file() => {}
            Ok(_) => {
                return Err(format!(
                    "output {p}: a link to something that is not a regular file; refusing to replace it"
                ))
            }
            Err(_) => {}
        },
        Ok(m) if !m.is_file() => {
            return Err(format!(
                "output {p}: not a regular file (a device, directory, FIFO or socket); refusing to replace it"
            ));
        }
        Ok(m) if m.permissions().readonly() => return Err(format!("output {p}: the file is read-only")),
        Ok(_) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(format!("output {p}: {e}")),
    }
    if path.file_name().is_none() {
        return Err(format!("output {p}: not a file name"));
    }
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    match std::fs::metadata(dir) {
        Ok(m) if !m.is_dir() => Err(format!("output {p}: {} is not a directory", dir.display())),
        Ok(m) if m.permissions().readonly() => Err(format!("output {p}: directory {} is read-only", dir.display())),
        Ok(_) => Ok(()),
        // Made by the writer (create_dir_all) when its parents allow.
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(format!("output {p}: directory {}: {e}", dir.display())),
    }
}

/// Write `bytes` to `path` atomically: to a temporary file in the same directory, flushed to
/// disk, then renamed over `path` (checked with [`check_output`] first, so only a regular file
/// is ever replaced), so an interrupted run never leaves a half-written file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), String> {
    check_output(path)?;
    let p = path.display();
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| format!("output {p}: {e}"))?;
    let name = path.file_name().ok_or_else(|| format!("output {p}: not a file name"))?;
    let tmp = dir.join(format!(".{}.tmp.{}", name.to_string_lossy(), std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(|e| format!("output {p}: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xml_depth_counts_elements_not_comments_or_self_closing_tags() {
        assert_eq!(xml_depth("<a><b/><c><d></d></c></a>", 64), 3);
        assert_eq!(xml_depth("<?xml version='1.0'?><!-- <x><y><z> --><a><![CDATA[<q><r>]]></a>", 64), 1);
        let deep = "<a>".repeat(20_000) + &"</a>".repeat(20_000);
        assert_eq!(xml_depth(&deep, 64), 65);
        assert!(check_xml_depth(&deep, "t.urdf").unwrap_err().contains("more than 64 levels"));
    }

    #[test]
    fn outputs_that_are_not_regular_files_are_refused() {
        assert!(check_output(Path::new("/dev/null")).unwrap_err().contains("not a regular file"));
        assert!(check_output(Path::new("/tmp")).unwrap_err().contains("not a regular file"));
        assert!(write_atomic(Path::new("/dev/full"), b"x").unwrap_err().contains("not a regular file"));
        let dir = std::env::temp_dir().join(format!("amber-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("out.json");
        write_atomic(&f, b"1").unwrap();
        write_atomic(&f, b"2").unwrap();
        assert_eq!(std::fs::read(&f).unwrap(), b"2");
        assert!(check_output(&f.join("x")).unwrap_err().contains("Not a directory"));
        assert!(read_text(&f, 0, "library").unwrap_err().contains("limit of 0 bytes"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
