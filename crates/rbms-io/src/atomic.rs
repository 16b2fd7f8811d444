//! Output files are written to a temporary file beside the target and
//! renamed into place, so an interrupted or failed write never leaves a
//! partial file that looks complete.
//!
//! A destination that exists and is neither a regular file nor a directory
//! (`/dev/null`, a FIFO, a terminal) is written through instead: renaming
//! over it would replace the device with a plain file. A symbolic link is
//! followed, so the file it points at is replaced and the link kept.

use std::error::Error;
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Writing a file failed: names the file; the cause is its source.
#[derive(Debug, thiserror::Error)]
#[error("writing {}", path.display())]
pub struct WriteError {
    /// The destination.
    pub path: PathBuf,
    /// What went wrong.
    pub source: WriteFailure,
}

/// What went wrong in an atomic write, naming the file at fault: the
/// error of [`temp_path`] and [`commit`], and the cause of a
/// [`WriteError`].
#[derive(Debug, thiserror::Error)]
pub enum WriteFailure {
    #[error("cannot create {}", tmp.display())]
    Create {
        tmp: PathBuf,
        source: std::io::Error,
    },
    /// The content could not be produced (the `fill` closure's error).
    #[error(transparent)]
    Fill(Box<dyn Error + Send + Sync>),
    /// Flushing or syncing the temporary file, or reading it back to copy
    /// it into a device.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error("{} is a symbolic link to nothing (point it at a file or remove it)", path.display())]
    DanglingLink { path: PathBuf },
    #[error("cannot open {} for writing", target.display())]
    Open {
        target: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot write into {}", target.display())]
    Copy {
        target: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot move the output into {}", target.display())]
    Rename {
        target: PathBuf,
        source: std::io::Error,
    },
}

/// Write `path` through `fill`, atomically: either the whole new content is
/// there afterwards, or the old state (no file, or the old file) is kept.
/// `fill`'s error may be any error (an `anyhow::Error` too); it becomes
/// the [`WriteFailure::Fill`] cause.
pub fn write_atomically<E>(
    path: &Path,
    fill: impl FnOnce(&mut dyn Write) -> Result<(), E>,
) -> Result<(), WriteError>
where
    E: Into<Box<dyn Error + Send + Sync>>,
{
    let result = (|| -> Result<(), WriteFailure> {
        let tmp = temp_path(path, "")?;
        let written = (|| -> Result<(), WriteFailure> {
            let file = File::create(&tmp).map_err(|source| WriteFailure::Create {
                tmp: tmp.clone(),
                source,
            })?;
            let mut w = BufWriter::new(file);
            fill(&mut w).map_err(|e| WriteFailure::Fill(e.into()))?;
            let file = w.into_inner().map_err(|e| e.into_error())?;
            file.sync_all()?;
            Ok(())
        })();
        match written {
            Ok(()) => commit(&tmp, path),
            Err(e) => {
                let _ = std::fs::remove_file(&tmp);
                Err(e)
            }
        }
    })();
    result.map_err(|source| WriteError {
        path: path.to_path_buf(),
        source,
    })
}

/// A fresh temporary path for `path`'s content, ending in `suffix`, unique
/// within this process and across processes: beside `path`'s real target
/// (a symbolic link is followed) so that the rename stays on one file
/// system, or in the system's temporary directory when the target is a
/// device or FIFO (its directory, `/dev`, may not be writable).
pub fn temp_path(path: &Path, suffix: &str) -> Result<PathBuf, WriteFailure> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let target = real_target(path)?;
    let name = target
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = format!(
        ".{name}.tmp-{}-{}{suffix}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    );
    Ok(if is_special(&target) {
        std::env::temp_dir().join(name)
    } else {
        target.with_file_name(name)
    })
}

/// Put the finished temporary file `tmp` (from [`temp_path`]) in `path`'s
/// place: renamed over a regular file (or where there is none), copied
/// into anything else that can be opened for writing. `tmp` is gone
/// afterwards, also on failure.
pub fn commit(tmp: &Path, path: &Path) -> Result<(), WriteFailure> {
    let result = (|| -> Result<(), WriteFailure> {
        let target = real_target(path)?;
        if is_special(&target) {
            let mut out = OpenOptions::new()
                .write(true)
                .open(&target)
                .map_err(|source| WriteFailure::Open {
                    target: target.clone(),
                    source,
                })?;
            std::io::copy(&mut File::open(tmp)?, &mut out).map_err(|source| {
                WriteFailure::Copy {
                    target: target.clone(),
                    source,
                }
            })?;
            Ok(())
        } else {
            std::fs::rename(tmp, &target).map_err(|source| WriteFailure::Rename { target, source })
        }
    })();
    let _ = std::fs::remove_file(tmp);
    result
}

/// Whether `path` exists and is neither a regular file nor a directory.
fn is_special(path: &Path) -> bool {
    std::fs::metadata(path).is_ok_and(|m| !m.is_file() && !m.is_dir())
}

/// `path`, or the file a symbolic link at `path` points at.
fn real_target(path: &Path) -> Result<PathBuf, WriteFailure> {
    match std::fs::symlink_metadata(path) {
        Ok(meta) if meta.file_type().is_symlink() => match std::fs::canonicalize(path) {
            Ok(target) => Ok(target),
            Err(_) => Err(WriteFailure::DanglingLink {
                path: path.to_path_buf(),
            }),
        },
        _ => Ok(path.to_path_buf()),
    }
}

#[cfg(all(test, unix))]
mod tests {
    use super::*;
    use std::io::Read;
    use std::os::unix::fs::FileTypeExt;
    use std::process::Command;

    fn write_text(path: &Path, text: &str) -> Result<(), WriteError> {
        write_atomically(path, |w| w.write_all(text.as_bytes()))
    }

    fn leftovers(dir: &Path) -> Vec<String> {
        std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains(".tmp-"))
            .collect()
    }

    #[test]
    fn a_regular_file_is_replaced_whole() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.txt");
        write_text(&path, "first version, longer").unwrap();
        write_text(&path, "second").unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "second");
        assert!(leftovers(dir.path()).is_empty());
    }

    #[test]
    fn a_failed_fill_keeps_the_old_file_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.txt");
        write_text(&path, "old").unwrap();
        let err = write_atomically(&path, |w| {
            w.write_all(b"half")?;
            Err(std::io::Error::other("the producer failed"))
        })
        .unwrap_err();
        let err = crate::error_chain(&err);
        assert!(
            err.starts_with(&format!("writing {}", path.display()))
                && err.contains("the producer failed"),
            "{err}"
        );
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "old");
        assert!(leftovers(dir.path()).is_empty());
    }

    /// The `--out /dev/null` case (a device must stay a device), on a FIFO
    /// so that a regression cannot damage the machine's `/dev/null`.
    #[test]
    fn a_fifo_is_written_through_and_stays_a_fifo() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("pipe");
        let made = Command::new("mkfifo").arg(&fifo).status().unwrap();
        assert!(made.success(), "mkfifo failed");
        let reader = {
            let fifo = fifo.clone();
            std::thread::spawn(move || {
                let mut text = String::new();
                File::open(&fifo)
                    .unwrap()
                    .read_to_string(&mut text)
                    .unwrap();
                text
            })
        };
        write_text(&fifo, "through the pipe").unwrap();
        // Checked before joining: had the FIFO been replaced, the reader
        // would wait on it forever.
        let kind = std::fs::symlink_metadata(&fifo).unwrap().file_type();
        assert!(kind.is_fifo(), "the FIFO was replaced: {kind:?}");
        assert_eq!(reader.join().unwrap(), "through the pipe");
        assert!(leftovers(dir.path()).is_empty());
    }

    #[test]
    fn a_symbolic_link_is_kept_and_its_target_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("real.txt");
        let link = dir.path().join("link.txt");
        write_text(&target, "old").unwrap();
        std::os::unix::fs::symlink(&target, &link).unwrap();
        write_text(&link, "new").unwrap();
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "new");
        assert!(leftovers(dir.path()).is_empty());
    }

    #[test]
    fn a_dangling_link_and_a_directory_are_clear_errors() {
        let dir = tempfile::tempdir().unwrap();
        let link = dir.path().join("dangling.txt");
        std::os::unix::fs::symlink(dir.path().join("missing"), &link).unwrap();
        let err = crate::error_chain(&write_text(&link, "x").unwrap_err());
        assert!(err.contains("symbolic link to nothing"), "{err}");
        let sub = dir.path().join("sub");
        std::fs::create_dir(&sub).unwrap();
        let err = crate::error_chain(&write_text(&sub, "x").unwrap_err());
        assert!(err.contains("sub"), "{err}");
        assert!(sub.is_dir());
        assert!(leftovers(dir.path()).is_empty());
    }
}
