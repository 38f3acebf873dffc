//! Reading configuration files with a bound: [`read_text_file`] and the one wording of what
//! a file is, [`file_kind`].

use std::path::Path;

use crate::{MAX_SCENARIO_BYTES, ScenarioError};

/// What a file is, for an error message ("a FIFO (named pipe)", "a character device", ...):
/// the one wording of the readers here and the writers of `runlog::output`.
pub fn file_kind(ft: &std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt as _;
    if ft.is_symlink() {
        "a symbolic link"
    } else if ft.is_dir() {
        "a directory"
    } else if ft.is_fifo() {
        "a FIFO (named pipe)"
    } else if ft.is_char_device() {
        "a character device"
    } else if ft.is_block_device() {
        "a block device"
    } else if ft.is_socket() {
        "a socket"
    } else if ft.is_file() {
        "a regular file"
    } else {
        "an unknown kind of file"
    }
}

/// Reads a configuration file (a scenario, `coordinator launch`'s hosts file; `what` names
/// it in errors): a regular file of at most [`MAX_SCENARIO_BYTES`], read with that bound, so
/// a FIFO, a device or a huge file is refused instead of hanging or exhausting memory.
pub fn read_text_file(path: &Path, what: &str) -> Result<String, ScenarioError> {
    use std::io::Read as _;
    use std::os::unix::fs::OpenOptionsExt as _;
    let io = |cause| ScenarioError::Io {
        file: path.to_path_buf(),
        cause,
    };
    let refuse = |reason: String| ScenarioError::File {
        file: path.to_path_buf(),
        reason,
    };
    // O_NONBLOCK: opening a FIFO for reading must not wait for a writer.
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(io)?;
    let meta = file.metadata().map_err(io)?;
    let ft = meta.file_type();
    if !ft.is_file() {
        let kind = file_kind(&ft);
        return Err(refuse(format!("{kind}; a {what} must be a regular file")));
    }
    let limit = MAX_SCENARIO_BYTES;
    if meta.len() > limit {
        return Err(refuse(format!(
            "{} bytes; a {what} may have at most {limit} bytes (1 MiB)",
            meta.len()
        )));
    }
    let mut bytes = Vec::with_capacity(usize::try_from(meta.len()).unwrap_or(0));
    file.take(limit + 1).read_to_end(&mut bytes).map_err(io)?;
    if bytes.len() as u64 > limit {
        return Err(refuse(format!(
            "grew beyond {limit} bytes (1 MiB) while it was read"
        )));
    }
    String::from_utf8(bytes).map_err(|e| {
        refuse(format!(
            "not UTF-8 text (invalid byte at offset {})",
            e.utf8_error().valid_up_to()
        ))
    })
}
