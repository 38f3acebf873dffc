//! Removal of a run's iceoryx2 files once all its processes are gone.
//!
//! iceoryx2 names every file of a run with the run's prefix (`lg_<run-id>_`, see
//! [`messages::iceoryx_prefix`]): shared-memory segments `/dev/shm/<prefix>*` and the
//! service/node/event files below its root path (`/tmp/iceoryx2/` by default). Even after a
//! clean exit a small `<prefix>…global_mgmt` segment stays by design, so the coordinator
//! removes everything carrying its prefix at the end. Nothing without the prefix is touched.

use std::path::{Path, PathBuf};

use iceoryx2::prelude::SemanticString as _;

/// Where POSIX shared memory lives on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// The iceoryx2 root path of `cfg` as a file-system path.
pub fn root_path(cfg: &iceoryx2::config::Config) -> PathBuf {
    PathBuf::from(String::from_utf8_lossy(cfg.global.root_path().as_bytes()).into_owned())
}

/// Every file or directory below `dir` (recursively) whose name starts with `prefix`.
pub fn find_prefixed(dir: &Path, prefix: &str, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let matches = entry.file_name().to_string_lossy().starts_with(prefix);
        let is_dir = entry.file_type().map(|t| t.is_dir()).unwrap_or(false);
        if matches {
            out.push(path);
        } else if is_dir {
            find_prefixed(&path, prefix, out);
        }
    }
}

/// The run's files still present: `/dev/shm/<prefix>*` and `<root>/**/<prefix>*`.
pub fn leftovers(prefix: &str, root: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Ok(entries) = std::fs::read_dir(SHM_DIR) {
        for entry in entries.flatten() {
            if entry.file_name().to_string_lossy().starts_with(prefix) {
                out.push(entry.path());
            }
        }
    }
    find_prefixed(root, prefix, &mut out);
    out
}

/// Removes every leftover of the run; returns the paths that could not be removed.
pub fn remove_run_files(prefix: &str, root: &Path) -> Vec<PathBuf> {
    let mut failed = Vec::new();
    for path in leftovers(prefix, root) {
        let r = if path.is_dir() {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        if let Err(e) = r
            && e.kind() != std::io::ErrorKind::NotFound
        {
            tracing::warn!(path = %path.display(), error = %e, "cannot remove run file");
            failed.push(path);
        } else {
            remove_node_dir(&path, root);
        }
    }
    failed
}

/// A node's files live in a directory named by its node id (`<root>/nodes/<id>/<prefix>…`),
/// which carries no prefix: once the run's files in it are gone (a killed agent's, removed by
/// the coordinator), the empty directory is the run's too. Only a directory two levels below
/// the root, and only if empty (`remove_dir` refuses otherwise), so `<root>/nodes` and
/// `<root>/services` themselves and any other node's directory stay.
fn remove_node_dir(removed: &Path, root: &Path) {
    let Some(dir) = removed.parent() else {
        return;
    };
    if dir.parent().and_then(Path::parent) == Some(root) {
        let _ = std::fs::remove_dir(dir);
    }
}

/// The coordinator pid encoded in a run id made by [`messages::RunId::generate`]
/// (`<pid hex>-<random hex>`).
fn run_pid(run: &str) -> Option<u32> {
    let (pid, rest) = run.split_once('-')?;
    if rest.is_empty() || !rest.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    u32::from_str_radix(pid, 16).ok()
}

/// Removes the files of earlier runs whose coordinator is dead and none of whose processes
/// is alive (e.g. after the coordinator was SIGKILLed: its `global_mgmt` segment and anything
/// else with the run's prefix). Conservative: a run whose id does not encode a pid, or whose
/// pid is alive, is left alone. Returns the run ids cleaned.
pub fn remove_stale_runs(root: &Path) -> Vec<String> {
    let Ok(entries) = std::fs::read_dir(SHM_DIR) else {
        return Vec::new();
    };
    let mut runs: Vec<String> = entries
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let rest = name.strip_prefix("lg_")?;
            let run = rest.split('_').next()?.to_owned();
            (!run.is_empty()).then_some(run)
        })
        .collect();
    runs.sort();
    runs.dedup();
    let mut cleaned = Vec::new();
    for run in runs {
        let Some(pid) = run_pid(&run) else { continue };
        if Path::new(&format!("/proc/{pid}")).exists() || any_process_mentions(&run) {
            continue;
        }
        let failed = remove_run_files(&format!("lg_{run}_"), root);
        if failed.is_empty() {
            cleaned.push(run);
        }
    }
    cleaned
}

/// Whether a live process has `needle` on its command line (an agent of that run).
fn any_process_mentions(needle: &str) -> bool {
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return false;
    };
    entries.flatten().any(|e| {
        e.file_name()
            .to_string_lossy()
            .bytes()
            .all(|b| b.is_ascii_digit())
            && std::fs::read(e.path().join("cmdline"))
                .is_ok_and(|c| String::from_utf8_lossy(&c).contains(needle))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_encode_the_coordinator_pid() -> Result<(), messages::MessagesError> {
        let id = messages::RunId::generate()?;
        assert_eq!(run_pid(id.as_str()), Some(std::process::id()));
        assert_eq!(run_pid("no-such-run"), None);
        assert_eq!(run_pid("cli-test"), None);
        assert_eq!(run_pid("1f-"), None);
        Ok(())
    }

    #[test]
    fn a_node_directory_emptied_of_the_run_files_goes_and_nothing_else() -> std::io::Result<()> {
        let root = std::env::temp_dir().join(format!("lg-cleanup-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let prefix = "lg_cleanup-test_";
        let ours = root.join("nodes").join("123");
        let shared = root.join("nodes").join("456");
        let services = root.join("services");
        for d in [&ours, &shared, &services] {
            std::fs::create_dir_all(d)?;
        }
        std::fs::write(ours.join(format!("{prefix}node")), b"x")?;
        std::fs::write(ours.join(format!("{prefix}details")), b"x")?;
        std::fs::write(shared.join(format!("{prefix}node")), b"x")?;
        std::fs::write(shared.join("lg_other-run_node"), b"x")?;
        std::fs::write(services.join(format!("{prefix}tick.service")), b"x")?;
        let empty_foreign = root.join("nodes").join("789");
        std::fs::create_dir_all(&empty_foreign)?;
        assert!(remove_run_files(prefix, &root).is_empty());
        assert!(!ours.exists(), "the run's emptied node directory stays");
        assert!(
            shared.join("lg_other-run_node").exists()
                && !shared.join(format!("{prefix}node")).exists()
        );
        assert!(services.exists() && root.join("nodes").exists());
        assert!(
            empty_foreign.exists(),
            "a directory the run had no files in was removed"
        );
        std::fs::remove_dir_all(&root)?;
        Ok(())
    }

    #[test]
    fn stale_files_of_a_dead_run_are_removed_live_ones_kept() -> std::io::Result<()> {
        // pid 0x7fff_fff0 does not exist; our own pid does.
        let dead = "lg_7ffffff0-abc_test.global_mgmt";
        let live = format!("lg_{:x}-abc_test.global_mgmt", std::process::id());
        for f in [dead, live.as_str()] {
            std::fs::write(Path::new(SHM_DIR).join(f), b"x")?;
        }
        let root = std::env::temp_dir().join("lg-no-root");
        let cleaned = remove_stale_runs(&root);
        assert!(cleaned.contains(&"7ffffff0-abc".to_owned()), "{cleaned:?}");
        assert!(!Path::new(SHM_DIR).join(dead).exists());
        assert!(Path::new(SHM_DIR).join(&live).exists());
        std::fs::remove_file(Path::new(SHM_DIR).join(&live))?;
        Ok(())
    }
}
