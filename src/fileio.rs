//! Shared pieces of the crate's binary file formats, and atomic writes.
//!
//! Every binary file starts with the same header, so any reader can tell what a file is before
//! trusting it:
//!
//! | bytes | content |
//! |---|---|
//! | 8 | magic, identifying the kind of file (e.g. `CUNLSET\0`) |
//! | 4 | format version, u32 little endian |
//! | 4 | length `n` of the embedded system config, u32 LE |
//! | n | the system config as TOML text (UTF-8) |
//!
//! The body follows; the last 8 bytes are an FNV-1a 64 checksum of everything before them.
//! Files are written to a temporary sibling and renamed into place, so a failed run never leaves
//! a partial output file behind and never clobbers the previous one.

use crate::config::SystemConfig;
use crate::error::{Error, Result};
use std::io::Write;
use std::path::Path;

/// FNV-1a 64-bit hash (tiny and dependency-free; used only to detect truncation or corruption).
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Remove `.NAME.PID.tmp` siblings of `name` in `dir` left by a process that no longer runs
/// (killed between create and rename). Only on Linux, where `/proc/PID` tells whether it runs;
/// elsewhere nothing is removed.
fn remove_stale_temporaries(dir: &Path, name: &str) {
    if !Path::new("/proc/self").exists() {
        return;
    }
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let prefix = format!(".{name}.");
    for e in entries.flatten() {
        let file = e.file_name();
        let Some(pid) = file
            .to_str()
            .and_then(|f| f.strip_prefix(&prefix))
            .and_then(|rest| rest.strip_suffix(".tmp"))
            .and_then(|pid| pid.parse::<u32>().ok())
        else {
            continue;
        };
        if pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists() {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// Write `bytes` to `path` atomically (temporary sibling, then rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let name = path
        .file_name()
        .ok_or_else(|| Error::Input(format!("output path {} has no file name", path.display())))?;
    let tmp = dir.join(format!(
        ".{}.{}.tmp",
        name.to_string_lossy(),
        std::process::id()
    ));
    remove_stale_temporaries(dir, &name.to_string_lossy());
    let result = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
        f.write_all(bytes).map_err(|e| Error::io(&tmp, e))?;
        f.sync_all().map_err(|e| Error::io(&tmp, e))?;
        std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Builds a file: header, body, checksum.
pub struct Writer {
    buf: Vec<u8>,
}

impl Writer {
    /// Start a file of kind `magic`, format `version`, embedding `config`.
    pub fn new(magic: &[u8; 8], version: u32, config: &SystemConfig) -> Self {
        let mut buf = Vec::new();
        buf.extend_from_slice(magic);
        buf.extend_from_slice(&version.to_le_bytes());
        let toml = config.to_toml();
        buf.extend_from_slice(&(toml.len() as u32).to_le_bytes());
        buf.extend_from_slice(toml.as_bytes());
        Self { buf }
    }

    /// Append a little-endian u32.
    pub fn u32(&mut self, v: u32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Append a little-endian u64.
    pub fn u64(&mut self, v: u64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Append a little-endian f64.
    pub fn f64(&mut self, v: f64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Append raw bytes.
    pub fn bytes(&mut self, b: &[u8]) {
        self.buf.extend_from_slice(b);
    }

    /// Finish with the checksum and write atomically to `path`.
    pub fn finish(mut self, path: &Path) -> Result<()> {
        let h = fnv1a(&self.buf);
        self.buf.extend_from_slice(&h.to_le_bytes());
        write_atomic(path, &self.buf)
    }
}

/// Reads a file written by [`Writer`], checking magic, version and checksum up front.
pub struct Reader<'a> {
    path: &'a Path,
    data: Vec<u8>,
    pos: usize,
    end: usize,
    /// The embedded config.
    pub config: SystemConfig,
    /// The format version found in the header.
    pub version: u32,
}

impl<'a> Reader<'a> {
    /// Open `path`, expecting kind `magic` (named `what` in errors) at format `version`.
    pub fn open(path: &'a Path, magic: &[u8; 8], version: u32, what: &str) -> Result<Self> {
        Self::open_versions(path, magic, &[version], what)
    }

    /// [`Reader::open`] accepting any of `versions` (the one found is [`Reader::version`]).
    pub fn open_versions(
        path: &'a Path,
        magic: &[u8; 8],
        versions: &[u32],
        what: &str,
    ) -> Result<Self> {
        let data = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        if data.len() < 24 || &data[..8] != magic {
            return Err(Error::format(path, format!("not a cuniform {what} file")));
        }
        let found = u32::from_le_bytes(data[8..12].try_into().expect("4 bytes"));
        if !versions.contains(&found) {
            return Err(Error::format(
                path,
                format!("{what} format version {found}, this build reads versions {versions:?}"),
            ));
        }
        let end = data.len() - 8;
        let stored = u64::from_le_bytes(data[end..].try_into().expect("8 bytes"));
        if fnv1a(&data[..end]) != stored {
            return Err(Error::format(
                path,
                "checksum mismatch (truncated or corrupted)",
            ));
        }
        let n = u32::from_le_bytes(data[12..16].try_into().expect("4 bytes")) as usize;
        if 16 + n > end {
            return Err(Error::format(
                path,
                "embedded config runs past the end of the file",
            ));
        }
        let text = std::str::from_utf8(&data[16..16 + n])
            .map_err(|_| Error::format(path, "embedded config is not UTF-8"))?;
        let config = SystemConfig::from_toml(text, path)?;
        Ok(Self {
            path,
            data,
            pos: 16 + n,
            end,
            config,
            version: found,
        })
    }

    fn take(&mut self, n: usize) -> Result<&[u8]> {
        if self.pos + n > self.end {
            return Err(Error::format(self.path, "unexpected end of file"));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    /// Read a little-endian u32.
    pub fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(
            self.take(4)?.try_into().expect("4 bytes"),
        ))
    }

    /// Read a little-endian u64.
    pub fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(
            self.take(8)?.try_into().expect("8 bytes"),
        ))
    }

    /// Read a little-endian f64.
    pub fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_le_bytes(
            self.take(8)?.try_into().expect("8 bytes"),
        ))
    }

    /// Read a count and check it is plausible for the bytes left (`min_bytes` per item).
    pub fn count(&mut self, min_bytes: usize) -> Result<usize> {
        let n = self.u64()? as usize;
        if n.saturating_mul(min_bytes) > self.end - self.pos {
            return Err(Error::format(
                self.path,
                "a length field exceeds the file size",
            ));
        }
        Ok(n)
    }

    /// Raw bytes.
    pub fn bytes(&mut self, n: usize) -> Result<&[u8]> {
        self.take(n)
    }

    /// Bytes of body left before the checksum.
    pub fn remaining(&self) -> usize {
        self.end - self.pos
    }

    /// Error unless the whole body has been read.
    pub fn done(&self) -> Result<()> {
        if self.pos == self.end {
            Ok(())
        } else {
            Err(Error::format(self.path, "trailing bytes after the body"))
        }
    }

    /// A format error about this file.
    pub fn error(&self, message: impl Into<String>) -> Error {
        Error::format(self.path, message)
    }
}

#[cfg(test)]
mod stale_tests {
    use super::*;

    #[test]
    fn stale_temporaries_of_dead_processes_are_removed() {
        let dir = tempfile::tempdir().unwrap();
        let dead = dir.path().join(".out.bin.4000000000.tmp");
        let live = dir.path().join(".out.bin.1.tmp");
        let other = dir.path().join(".other.bin.4000000000.tmp");
        for p in [&dead, &live, &other] {
            std::fs::write(p, b"partial").unwrap();
        }
        write_atomic(&dir.path().join("out.bin"), b"done").unwrap();
        assert_eq!(std::fs::read(dir.path().join("out.bin")).unwrap(), b"done");
        if Path::new("/proc/self").exists() {
            assert!(!dead.exists(), "the dead process's temporary is left");
        }
        assert!(live.exists(), "a running process's temporary was removed");
        assert!(other.exists(), "another file's temporary was removed");
    }
}
