//! Docs that cannot go stale silently (issue 26): every repository path and every
//! `crate::item` that README.md, ARCHITECTURE.md, EXPERIMENTS.md or docs/*.md names exists.
//!
//! - A **path** is a run of path characters with a `/` in it (`planner/src/filter/mod.rs`,
//!   `scenarios/settings/*.toml`, `.ci/run`). It is checked when its first segment is a
//!   top-level directory of the repository, or when it names a source file (`.rs`, `.sh`,
//!   `.py`) wherever it points; it must then exist (a `*` matches within one segment, one
//!   `{a,b}` group is expanded). Other paths are not the repository's: output files a run
//!   creates (`runs/...`, `sweeps/...`, `agents/agent-NNN.log`), addresses (`tcp/HOST`),
//!   ratios (`21/25`) and units (`m/s`); see [`RUNTIME_DIRS`], the one allowlist.
//! - An **item** is `crate::a::b` with `crate` a workspace library (`planner`, `runlog`, ...):
//!   each segment must be defined somewhere in that crate's `src/` (`fn`, `struct`, `enum`,
//!   `trait`, `mod`, `const`, `type`, `static`, `union`, `macro_rules!`, a `pub use`, an enum
//!   variant, or a module file or directory).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, ensure};
use localgames_tests::workspace_root;

/// Top-level directories that runs create (and `.gitignore` keeps out of the repository): a
/// path under them names an output, not a file of the repository. Also never checked, as
/// these are created at run time: `target/`.
const RUNTIME_DIRS: &[&str] = &["runs", "sweeps", "target"];

/// The documents checked, relative to the workspace root.
fn documents(root: &Path) -> Result<Vec<PathBuf>> {
    let mut docs: Vec<PathBuf> = ["README.md", "ARCHITECTURE.md", "EXPERIMENTS.md"]
        .iter()
        .map(PathBuf::from)
        .collect();
    let mut more: Vec<PathBuf> = std::fs::read_dir(root.join("docs"))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .filter_map(|p| p.strip_prefix(root).ok().map(Path::to_path_buf))
        .collect();
    more.sort();
    docs.extend(more);
    Ok(docs)
}

fn is_path_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || "_.*{},-/".contains(c)
}

fn is_ident_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// Path-like tokens of `text` with their 1-based line numbers.
fn path_tokens(text: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let chars: Vec<char> = line.chars().collect();
        let mut i = 0;
        while i < chars.len() {
            if !is_path_char(chars[i]) {
                i += 1;
                continue;
            }
            let start = i;
            while i < chars.len() && is_path_char(chars[i]) {
                i += 1;
            }
            // `scheme://...`, `crate::a/b` and `~/x` are not repository paths.
            if start > 0 && matches!(chars[start - 1], ':' | '~' | '$' | '@') {
                continue;
            }
            let token: String = chars[start..i].iter().collect();
            let token = token.trim_end_matches(['.', ',']).trim_start_matches(',');
            if token.contains('/') && !token.starts_with('/') {
                out.push((n + 1, token.to_string()));
            }
        }
    }
    out
}

/// Whether `token` claims to be a file of the repository (see the module doc).
fn is_repository_path(root: &Path, token: &str) -> bool {
    let token = token.trim_start_matches("./");
    let first = token.split('/').next().unwrap_or_default();
    if RUNTIME_DIRS.contains(&first) {
        return false;
    }
    let top_level_dir = !first.contains(['*', '{']) && root.join(first).is_dir();
    let source = [".rs", ".sh", ".py"]
        .iter()
        .any(|e| token.trim_end_matches('/').ends_with(e));
    top_level_dir || source
}

/// `pattern` (with `*` wildcards) matches `name`.
fn wildcard(pattern: &str, name: &str) -> bool {
    match pattern.split_once('*') {
        None => pattern == name,
        Some((head, rest)) => {
            let Some(tail) = name.strip_prefix(head) else {
                return false;
            };
            (0..=tail.len()).any(|k| tail.is_char_boundary(k) && wildcard(rest, &tail[k..]))
        }
    }
}

/// The existing files or directories `pattern` (relative to `dir`) names.
fn matches(dir: &Path, pattern: &str) -> usize {
    let pattern = pattern.trim_end_matches('/');
    let (seg, rest) = match pattern.split_once('/') {
        Some((s, r)) => (s, Some(r)),
        None => (pattern, None),
    };
    let found: Vec<PathBuf> = if seg.contains('*') {
        std::fs::read_dir(dir)
            .map(|rd| {
                rd.flatten()
                    .filter(|e| wildcard(seg, &e.file_name().to_string_lossy()))
                    .map(|e| e.path())
                    .collect()
            })
            .unwrap_or_default()
    } else {
        let p = dir.join(seg);
        if p.exists() { vec![p] } else { vec![] }
    };
    match rest {
        None => found.len(),
        Some(r) => found.iter().map(|p| matches(p, r)).sum(),
    }
}

/// `a/{b,c}/d` -> `a/b/d`, `a/c/d` (one group).
fn expand_braces(token: &str) -> Vec<String> {
    if let (Some(open), Some(close)) = (token.find('{'), token.find('}'))
        && open < close
    {
        return token[open + 1..close]
            .split(',')
            .map(|alt| format!("{}{}{}", &token[..open], alt.trim(), &token[close + 1..]))
            .collect();
    }
    vec![token.to_string()]
}

/// The repository paths that `text` names and that do not exist.
fn missing_paths(root: &Path, text: &str) -> Vec<(usize, String)> {
    path_tokens(text)
        .into_iter()
        .filter(|(_, t)| is_repository_path(root, t))
        .filter(|(_, t)| {
            let t = t.trim_start_matches("./");
            expand_braces(t).iter().any(|p| matches(root, p) == 0)
        })
        .collect()
}

/// `target/release/NAME` (or `debug`) tokens of `text` whose NAME is not a binary that the
/// workspace builds: a build product does not exist in a fresh clone, so it is checked
/// against the manifests, not the disk.
fn missing_binaries(text: &str, binaries: &[String]) -> Vec<(usize, String)> {
    path_tokens(text)
        .into_iter()
        .filter(|(_, t)| {
            let t = t.trim_start_matches("./");
            let name = t
                .strip_prefix("target/release/")
                .or_else(|| t.strip_prefix("target/debug/"));
            name.is_some_and(|n| !n.contains('/') && !binaries.iter().any(|b| b == n))
        })
        .collect()
}

/// The binaries the workspace builds: each `[[bin]]` name, and the package name of a member
/// with a `src/main.rs` and no `[[bin]]`.
fn workspace_binaries(root: &Path) -> Result<Vec<String>> {
    let mut out = Vec::new();
    for (m, own) in workspace_members(root)? {
        let bins: Vec<String> = own
            .get("bin")
            .and_then(|b| b.as_array())
            .into_iter()
            .flatten()
            .filter_map(|b| b.get("name").and_then(|n| n.as_str()).map(str::to_string))
            .collect();
        if bins.is_empty() && root.join(&m).join("src/main.rs").is_file() {
            let name = own.get("package").and_then(|p| p.get("name"));
            out.extend(name.and_then(|n| n.as_str()).map(str::to_string));
        }
        out.extend(bins);
    }
    Ok(out)
}

/// The workspace's members: each one's directory (as `[workspace] members` names it) and its
/// parsed `Cargo.toml`.
fn workspace_members(root: &Path) -> Result<Vec<(String, toml::Table)>> {
    let manifest: toml::Table = std::fs::read_to_string(root.join("Cargo.toml"))?.parse()?;
    let members = manifest
        .get("workspace")
        .and_then(|w| w.get("members"))
        .and_then(|m| m.as_array())
        .context("no [workspace] members")?;
    let mut out = Vec::new();
    for m in members {
        let m = m.as_str().context("member")?;
        let own: toml::Table = std::fs::read_to_string(root.join(m).join("Cargo.toml"))?.parse()?;
        out.push((m.to_string(), own));
    }
    Ok(out)
}

/// The workspace's library crates: name as used in Rust paths -> its `src/` directory.
fn workspace_crates(root: &Path) -> Result<BTreeMap<String, PathBuf>> {
    let mut crates = BTreeMap::new();
    for (m, own) in workspace_members(root)? {
        let dir = root.join(m);
        let name = own
            .get("package")
            .and_then(|p| p.get("name"))
            .and_then(|n| n.as_str())
            .with_context(|| format!("{}: no package name", dir.display()))?;
        crates.insert(name.replace('-', "_"), dir.join("src"));
    }
    Ok(crates)
}

/// `crate::a::b` paths of `text` whose crate is one of `crates`.
fn item_tokens(text: &str, crates: &BTreeMap<String, PathBuf>) -> Vec<(usize, Vec<String>)> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let chars: Vec<char> = line.chars().collect();
        let mut i = 0;
        while i < chars.len() {
            if !is_ident_char(chars[i]) || (i > 0 && (is_ident_char(chars[i - 1]))) {
                i += 1;
                continue;
            }
            // A path not rooted here (`x::planner::y`) is not a crate path.
            let rooted = !(i >= 2 && chars[i - 1] == ':' && chars[i - 2] == ':');
            let mut segs = Vec::new();
            let mut j = i;
            loop {
                let s = j;
                while j < chars.len() && is_ident_char(chars[j]) {
                    j += 1;
                }
                segs.push(chars[s..j].iter().collect::<String>());
                let more = j + 2 < chars.len()
                    && chars[j] == ':'
                    && chars[j + 1] == ':'
                    && is_ident_char(chars[j + 2]);
                if !more {
                    break;
                }
                j += 2;
            }
            if rooted && segs.len() > 1 && crates.contains_key(&segs[0]) {
                out.push((n + 1, segs));
            }
            i = j.max(i + 1);
        }
    }
    out
}

/// The text of every `.rs` file under `dir`, and the names of its files (stems) and
/// directories.
#[derive(Default)]
struct CrateSource {
    text: String,
    modules: Vec<String>,
}

impl CrateSource {
    fn read(dir: &Path) -> Result<Self> {
        let mut src = Self::default();
        let mut stack = vec![dir.to_path_buf()];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).with_context(|| d.display().to_string())? {
                let p = e?.path();
                let stem = p
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default();
                if p.is_dir() {
                    src.modules.push(stem);
                    stack.push(p);
                } else if p.extension().is_some_and(|x| x == "rs") {
                    src.modules.push(stem);
                    src.text.push_str(&std::fs::read_to_string(&p)?);
                    src.text.push('\n');
                }
            }
        }
        Ok(src)
    }

    /// `name` is defined (or re-exported) somewhere in this source.
    fn defines(&self, name: &str) -> bool {
        if self.modules.iter().any(|m| m == name) {
            return true;
        }
        let word = |s: &str| {
            s.strip_prefix(name)
                .is_some_and(|rest| !rest.starts_with(is_ident_char))
        };
        self.text.lines().any(|line| {
            let l = line.trim_start();
            let l = l
                .strip_prefix("pub(crate) ")
                .or_else(|| l.strip_prefix("pub "))
                .unwrap_or(l);
            let l = l
                .strip_prefix("async ")
                .or_else(|| l.strip_prefix("unsafe "))
                .or_else(|| l.strip_prefix("const fn "))
                .map_or(l, |r| r);
            let keyword = [
                "fn ",
                "struct ",
                "enum ",
                "trait ",
                "mod ",
                "const ",
                "type ",
                "static ",
                "union ",
                "macro_rules! ",
            ]
            .iter()
            .any(|k| l.strip_prefix(k).is_some_and(word));
            // An enum variant: the name alone at the start of a line, then `,` `(` `{` `=`.
            let variant = word(l)
                && l[name.len()..]
                    .trim_start()
                    .chars()
                    .next()
                    .is_none_or(|c| ",({=".contains(c));
            let reexport =
                l.starts_with("use ") && l.split(|c: char| !is_ident_char(c)).any(|w| w == name);
            keyword || variant || reexport
        })
    }
}

/// The `crate::item` paths of `text` with a segment that its crate does not define.
fn missing_items(
    text: &str,
    crates: &BTreeMap<String, PathBuf>,
    sources: &mut BTreeMap<String, CrateSource>,
) -> Result<Vec<(usize, String)>> {
    let mut out = Vec::new();
    for (line, segs) in item_tokens(text, crates) {
        let krate = &segs[0];
        if !sources.contains_key(krate) {
            sources.insert(krate.clone(), CrateSource::read(&crates[krate])?);
        }
        let src = &sources[krate];
        if let Some(bad) = segs[1..].iter().find(|s| !src.defines(s)) {
            out.push((
                line,
                format!("{} ({bad} is not defined in {krate})", segs.join("::")),
            ));
        }
    }
    Ok(out)
}

#[test]
fn every_path_and_item_the_docs_name_exists() -> Result<()> {
    let root = workspace_root();
    let crates = workspace_crates(&root)?;
    ensure!(crates.contains_key("planner"), "crates: {crates:?}");
    let binaries = workspace_binaries(&root)?;
    ensure!(
        ["agent", "coordinator", "bench-wake"]
            .iter()
            .all(|b| binaries.iter().any(|x| x == b)),
        "binaries: {binaries:?}"
    );
    let mut sources = BTreeMap::new();
    let mut stale = Vec::new();
    let (mut paths, mut items) = (0, 0);
    for doc in documents(&root)? {
        let text = std::fs::read_to_string(root.join(&doc))
            .with_context(|| format!("reading {}", doc.display()))?;
        paths += path_tokens(&text)
            .iter()
            .filter(|(_, t)| is_repository_path(&root, t))
            .count();
        items += item_tokens(&text, &crates).len();
        for (line, what) in missing_paths(&root, &text) {
            stale.push(format!("{}:{line}: no such path: {what}", doc.display()));
        }
        for (line, what) in missing_binaries(&text, &binaries) {
            stale.push(format!("{}:{line}: no such binary: {what}", doc.display()));
        }
        for (line, what) in missing_items(&text, &crates, &mut sources)? {
            stale.push(format!("{}:{line}: no such item: {what}", doc.display()));
        }
    }
    println!("checked {paths} repository paths and {items} crate::item paths");
    // The check found something to check: a tokenizer that finds nothing passes vacuously.
    ensure!(paths > 50 && items > 30, "{paths} paths, {items} items");
    ensure!(
        stale.is_empty(),
        "the docs name {} things that do not exist (the code is the truth: fix the docs):\n{}",
        stale.len(),
        stale.join("\n")
    );
    Ok(())
}

/// The checker finds planted stale names, and passes the good ones next to them.
#[test]
fn the_docs_check_catches_planted_stale_names() -> Result<()> {
    let root = workspace_root();
    let crates = workspace_crates(&root)?;
    let mut sources = BTreeMap::new();
    let text = "See `planner/src/filter/backup.rs` and scenarios/grid5x5.toml, planner/src/filter/gone.rs.\n\
                Also scripts/x.sh, planner/src/filter/mod.rs and `scenarios/settings/*.toml`.\n\
                planner/src/{dynamics,filter}/mod.rs and planner/src/{dynamics,nothing}/mod.rs\n\
                Output goes to runs/grid3x3/log.bin over tcp/HOST:7447 at 21/25 m/s.\n\
                Items: `planner::filter::SafetyFilter`, planner::filter::NoSuchFilter,\n\
                runlog::files, runlog::nothing::RUN_FILES and scenario::ModelKind::Quadrotor.\n\
                https://example.org/planner/src/x.rs is not ours.\n\
                Run ./target/release/coordinator, ./target/release/bench-wake, ./planner/src/gone.rs\n\
                and target/debug/no-such-binary.\n";
    let paths: Vec<String> = missing_paths(&root, text)
        .into_iter()
        .map(|(l, p)| format!("{l}:{p}"))
        .collect();
    ensure!(
        paths
            == [
                "1:planner/src/filter/gone.rs",
                "2:scripts/x.sh",
                "3:planner/src/{dynamics,nothing}/mod.rs",
                "8:./planner/src/gone.rs"
            ],
        "{paths:?}"
    );
    let binaries: Vec<String> = missing_binaries(text, &workspace_binaries(&root)?)
        .into_iter()
        .map(|(l, p)| format!("{l}:{p}"))
        .collect();
    ensure!(
        binaries == ["9:target/debug/no-such-binary"],
        "{binaries:?}"
    );
    let items: Vec<String> = missing_items(text, &crates, &mut sources)?
        .into_iter()
        .map(|(l, p)| format!("{l}:{p}"))
        .collect();
    ensure!(
        items
            == [
                "5:planner::filter::NoSuchFilter (NoSuchFilter is not defined in planner)",
                "6:runlog::nothing::RUN_FILES (nothing is not defined in runlog)"
            ],
        "{items:?}"
    );
    Ok(())
}

/// Each workspace member's `[dependencies]` and `[dev-dependencies]`, by member directory.
fn manifest_dependencies(root: &Path) -> Result<BTreeMap<String, Vec<String>>> {
    let mut out = BTreeMap::new();
    for (m, own) in workspace_members(root)? {
        let deps = ["dependencies", "dev-dependencies"]
            .iter()
            .filter_map(|k| own.get(*k).and_then(|d| d.as_table()))
            .flat_map(|t| t.keys().cloned())
            .collect();
        out.insert(m, deps);
    }
    Ok(out)
}

/// `text` without its parenthesized parts.
fn without_parentheses(text: &str) -> String {
    let mut depth = 0usize;
    text.chars()
        .filter(|&c| {
            match c {
                '(' => depth += 1,
                ')' => depth = depth.saturating_sub(1),
                _ => return depth == 0,
            }
            false
        })
        .collect()
}

/// ARCHITECTURE.md's crate table: crate -> the names in its "uses" column (before any `;`,
/// without parenthesized remarks).
fn crate_table(architecture: &str) -> BTreeMap<String, Vec<String>> {
    let mut out = BTreeMap::new();
    for line in architecture.lines() {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        if cells.len() < 4 || !cells[1].starts_with('`') {
            continue;
        }
        let name = cells[1].trim_start_matches('`');
        let name = name[..name.find('`').unwrap_or(name.len())].to_string();
        let uses = cells[2].split(';').next().unwrap_or_default();
        let uses = without_parentheses(uses)
            .split(',')
            .map(|u| u.trim().to_string())
            .filter(|u| !u.is_empty())
            .collect();
        out.insert(name, uses);
    }
    out
}

/// ARCHITECTURE.md's layers: crate -> layer number.
fn layers(architecture: &str) -> BTreeMap<String, usize> {
    let mut out = BTreeMap::new();
    for line in architecture.lines() {
        let Some(rest) = line.strip_prefix("layer ") else {
            continue;
        };
        let mut words = rest.splitn(2, ' ');
        let Some(n) = words.next().and_then(|n| n.parse().ok()) else {
            continue;
        };
        for name in without_parentheses(words.next().unwrap_or_default()).split(',') {
            out.insert(name.trim().to_string(), n);
        }
    }
    out
}

#[test]
fn the_crate_table_and_layers_match_the_manifests() -> Result<()> {
    let root = workspace_root();
    let text = std::fs::read_to_string(root.join("ARCHITECTURE.md"))?;
    let manifests = manifest_dependencies(&root)?;
    let table = crate_table(&text);
    let layers = layers(&text);
    let member = |dep: &str| manifests.contains_key(dep);
    let mut wrong = Vec::new();
    for (krate, deps) in &manifests {
        let Some(listed) = table.get(krate) else {
            wrong.push(format!("the crate table has no row for `{krate}`"));
            continue;
        };
        for d in listed {
            if !deps.contains(d) {
                wrong.push(format!(
                    "`{krate}` uses {d}, says the table; its Cargo.toml does not"
                ));
            }
        }
        for d in deps.iter().filter(|d| member(d)) {
            if !listed.contains(d) {
                wrong.push(format!(
                    "`{krate}` uses {d} (Cargo.toml); the table does not say so"
                ));
            }
            match (layers.get(krate), layers.get(d)) {
                (Some(a), Some(b)) if b < a => {}
                (Some(a), Some(b)) => wrong.push(format!(
                    "`{krate}` (layer {a}) uses {d} (layer {b}): an arrow must point to a lower layer"
                )),
                _ => wrong.push(format!("no layer for `{krate}` or {d}")),
            }
        }
    }
    for krate in table.keys().chain(layers.keys()) {
        if !member(krate) {
            wrong.push(format!(
                "ARCHITECTURE.md names the crate {krate}, not a workspace member"
            ));
        }
    }
    ensure!(
        wrong.is_empty(),
        "ARCHITECTURE.md's crates do not match the code:\n{}",
        wrong.join("\n")
    );
    Ok(())
}

/// The modules `crate_dir/src/lib.rs` declares, each with the modules of the same crate it
/// names as `crate::m` (lines that are not comments, in the module's file or directory, up to
/// its first `#[cfg(test)]`; files named `tests.rs` and directories `tests/` left out).
fn module_imports(
    crate_dir: &Path,
) -> Result<BTreeMap<String, std::collections::BTreeSet<String>>> {
    let src = crate_dir.join("src");
    let lib = std::fs::read_to_string(src.join("lib.rs"))?;
    let mut modules = BTreeMap::new();
    let mut test_next = false;
    for line in lib.lines().map(str::trim) {
        let decl = line.strip_prefix("pub ").unwrap_or(line);
        if let Some(m) = decl.strip_prefix("mod ").and_then(|m| m.strip_suffix(';'))
            && !test_next
        {
            modules.insert(m.to_string(), std::collections::BTreeSet::new());
        }
        test_next = line.starts_with("#[cfg(test)]");
    }
    let names: Vec<String> = modules.keys().cloned().collect();
    for (m, uses) in modules.iter_mut() {
        let mut files = vec![src.join(format!("{m}.rs"))];
        let mut stack = vec![src.join(m)];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
                let p = e.path();
                let name = e.file_name().to_string_lossy().into_owned();
                if p.is_dir() && name != "tests" {
                    stack.push(p);
                } else if name.ends_with(".rs") && name != "tests.rs" {
                    files.push(p);
                }
            }
        }
        for f in files.iter().filter(|f| f.is_file()) {
            let text = std::fs::read_to_string(f)?;
            for line in text.lines().map(str::trim) {
                if line.starts_with("#[cfg(test)]") {
                    break;
                }
                if line.starts_with("//") {
                    continue;
                }
                for (i, _) in line.match_indices("crate::") {
                    let rest = &line[i + "crate::".len()..];
                    let used: String = rest.chars().take_while(|&c| is_ident_char(c)).collect();
                    if used != *m && names.contains(&used) {
                        uses.insert(used);
                    }
                }
            }
        }
    }
    Ok(modules)
}

/// The `<crate> modules` block of ARCHITECTURE.md: module -> the modules its arrow names.
fn module_arrows(
    architecture: &str,
    krate: &str,
) -> Result<BTreeMap<String, std::collections::BTreeSet<String>>> {
    let header = format!("{krate} modules");
    let start = architecture
        .lines()
        .position(|l| l.trim() == header)
        .with_context(|| format!("ARCHITECTURE.md has no block starting `{header}`"))?;
    let mut out = BTreeMap::new();
    for line in architecture.lines().skip(start + 1) {
        if line.starts_with("```") {
            break;
        }
        let (from, to) = line
            .split_once("->")
            .with_context(|| format!("not an arrow: {line}"))?;
        let to: std::collections::BTreeSet<String> = to
            .split(',')
            .map(|t| t.trim().to_string())
            .filter(|t| !t.is_empty() && t != "nothing")
            .collect();
        for f in from.split(',') {
            ensure!(
                out.insert(f.trim().to_string(), to.clone()).is_none(),
                "{krate}: {} has two arrows",
                f.trim()
            );
        }
    }
    Ok(out)
}

#[test]
fn the_module_arrows_match_the_imports() -> Result<()> {
    let root = workspace_root();
    let text = std::fs::read_to_string(root.join("ARCHITECTURE.md"))?;
    let mut wrong = Vec::new();
    for krate in ["coordinator", "lab"] {
        let actual = module_imports(&root.join(krate))?;
        let said = module_arrows(&text, krate)?;
        ensure!(actual.len() > 5, "{krate}: modules {actual:?}");
        for (m, uses) in &actual {
            match said.get(m) {
                None => wrong.push(format!("{krate}: no arrow for module {m} (uses {uses:?})")),
                Some(s) if s != uses => wrong.push(format!(
                    "{krate}: {m} -> {}, says ARCHITECTURE.md; it uses {}",
                    s.iter().cloned().collect::<Vec<_>>().join(", "),
                    uses.iter().cloned().collect::<Vec<_>>().join(", ")
                )),
                Some(_) => {}
            }
        }
        for m in said.keys().filter(|m| !actual.contains_key(*m)) {
            wrong.push(format!(
                "{krate}: ARCHITECTURE.md has an arrow for {m}, not a module"
            ));
        }
    }
    ensure!(
        wrong.is_empty(),
        "ARCHITECTURE.md's module arrows do not match the code:\n{}",
        wrong.join("\n")
    );
    Ok(())
}
