//! Writing into a run directory without following links: the one way every writer of a run
//! (the coordinator, `export`, `plot`, `--profile`) creates its files and directories.
//!
//! A run directory can be shared (`--out` into a directory another user can write) or
//! reused (`--force`), so what is already there is not trusted:
//! - a file is only created or replaced when it is missing or a **regular file**: a symbolic
//!   link is not followed (`O_NOFOLLOW`), and a device node, FIFO or socket is refused before
//!   anything is opened or truncated (a FIFO is opened non-blocking, so it cannot hang the
//!   writer either);
//! - a directory is only used when it is a real directory, never a link to another one;
//! - a file written through a temporary ([`replace_regular`]) only replaces a regular file.
//!
//! Each refusal is an [`std::io::Error`] of kind `InvalidInput` that names the path and
//! what it is, so callers only add their context.

use std::fs::{File, OpenOptions};
use std::io;
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;

/// What `meta` is, for an error message (the wording of the readers, [`scenario::file_kind`]).
fn kind_of(meta: &std::fs::Metadata) -> &'static str {
    scenario::file_kind(&meta.file_type())
}

fn refuse(path: &Path, what: &str, expected: &str) -> io::Error {
    io::Error::new(
        io::ErrorKind::InvalidInput,
        format!(
            "{} is {what}, not {expected}: refusing to write through it",
            path.display()
        ),
    )
}

/// Checks that `path` is missing or a regular file (a link is not followed).
pub fn check_regular_or_missing(path: &Path) -> io::Result<()> {
    match std::fs::symlink_metadata(path) {
        Ok(meta) if meta.file_type().is_file() => Ok(()),
        Ok(meta) => Err(refuse(path, kind_of(&meta), "a regular file")),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e),
    }
}

/// Checks every one of `paths` with [`check_regular_or_missing`]: for outputs another library
/// opens itself (plotters' figure backends), as close to the drawing as it allows.
pub fn check_all_regular_or_missing(paths: &[&Path]) -> io::Result<()> {
    paths.iter().try_for_each(|p| check_regular_or_missing(p))
}

/// Creates `path`, or truncates it when it is a regular file, and opens it for writing.
/// Refuses a symbolic link, a device, a FIFO or a socket without truncating or blocking.
pub fn create_regular(path: &Path) -> io::Result<File> {
    check_regular_or_missing(path)?;
    // The check above can race with a rename by another process: the open itself refuses a
    // link (O_NOFOLLOW) and cannot block on a FIFO (O_NONBLOCK), and fstat sees what was
    // opened before anything is truncated.
    let file = OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(false)
        .custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK)
        .open(path)
        .map_err(|e| {
            if e.raw_os_error() == Some(libc::ELOOP) {
                refuse(path, "a symbolic link", "a regular file")
            } else {
                e
            }
        })?;
    let meta = file.metadata()?;
    if !meta.file_type().is_file() {
        return Err(refuse(path, kind_of(&meta), "a regular file"));
    }
    file.set_len(0)?;
    Ok(file)
}

/// Writes `bytes` to `path` through [`create_regular`].
pub fn write_regular(path: &Path, bytes: impl AsRef<[u8]>) -> io::Result<()> {
    use std::io::Write as _;
    create_regular(path)?.write_all(bytes.as_ref())
}

/// Creates the directory `path` (and its missing parents) unless it exists; refuses when
/// `path` is a symbolic link or anything but a directory.
pub fn ensure_dir(path: &Path) -> io::Result<()> {
    match std::fs::symlink_metadata(path) {
        Ok(meta) if meta.file_type().is_dir() => Ok(()),
        Ok(meta) => Err(refuse(path, kind_of(&meta), "a directory")),
        Err(e) if e.kind() == io::ErrorKind::NotFound => {
            std::fs::create_dir_all(path)?;
            // A link planted between the check and the creation is caught here.
            let meta = std::fs::symlink_metadata(path)?;
            if meta.file_type().is_dir() {
                Ok(())
            } else {
                Err(refuse(path, kind_of(&meta), "a directory"))
            }
        }
        Err(e) => Err(e),
    }
}

/// Renames the finished temporary `tmp` to `dest`, which must be missing or a regular file
/// (a rename over a link, device or FIFO would replace it).
pub fn replace_regular(tmp: &Path, dest: &Path) -> io::Result<()> {
    check_regular_or_missing(dest)?;
    std::fs::rename(tmp, dest)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::FileTypeExt as _;

    fn dir(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("lg-output-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("temp dir");
        d
    }

    fn is_refusal(r: io::Result<impl std::fmt::Debug>, what: &str) -> bool {
        match r {
            Err(e) => e.kind() == io::ErrorKind::InvalidInput && e.to_string().contains(what),
            Ok(v) => panic!("expected a refusal ({what}), got {v:?}"),
        }
    }

    #[test]
    fn links_fifos_and_devices_are_refused_and_left_alone() -> io::Result<()> {
        let d = dir("refuse");
        let victim = d.join("victim.txt");
        std::fs::write(&victim, b"foreign")?;
        let link = d.join("log.bin");
        std::os::unix::fs::symlink(&victim, &link)?;
        assert!(is_refusal(create_regular(&link), "symbolic link"));
        assert!(is_refusal(write_regular(&link, b"x"), "symbolic link"));
        assert_eq!(std::fs::read(&victim)?, b"foreign");

        let fifo = d.join("fifo");
        assert!(
            std::process::Command::new("mkfifo")
                .arg(&fifo)
                .status()?
                .success()
        );
        assert!(is_refusal(create_regular(&fifo), "FIFO"));

        assert!(is_refusal(create_regular(Path::new("/dev/null")), "device"));
        let tmp = d.join("tmp");
        std::fs::write(&tmp, b"new")?;
        assert!(is_refusal(
            replace_regular(&tmp, Path::new("/dev/null")),
            "device"
        ));
        assert!(is_refusal(replace_regular(&tmp, &fifo), "FIFO"));
        assert!(is_refusal(replace_regular(&tmp, &link), "symbolic link"));
        assert!(
            std::fs::symlink_metadata("/dev/null")?
                .file_type()
                .is_char_device()
        );

        let dir_link = d.join("agents");
        std::os::unix::fs::symlink(&d, &dir_link)?;
        assert!(is_refusal(ensure_dir(&dir_link), "symbolic link"));
        assert!(is_refusal(
            ensure_dir(&victim),
            "a regular file, not a directory"
        ));
        std::fs::remove_dir_all(&d)
    }

    #[test]
    fn regular_files_are_created_and_truncated_and_directories_made() -> io::Result<()> {
        let d = dir("ok");
        let f = d.join("summary.json");
        write_regular(&f, b"a longer first text")?;
        write_regular(&f, b"short")?;
        assert_eq!(std::fs::read(&f)?, b"short");
        let tmp = d.join("tmp");
        std::fs::write(&tmp, b"replaced")?;
        replace_regular(&tmp, &f)?;
        assert_eq!(std::fs::read(&f)?, b"replaced");
        let sub = d.join("agents/deeper");
        ensure_dir(&sub)?;
        ensure_dir(&sub)?;
        assert!(sub.is_dir());
        std::fs::remove_dir_all(&d)
    }
}
