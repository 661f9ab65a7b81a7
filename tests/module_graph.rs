//! Modules of one parent import one way, in every crate of the workspace: no two siblings import each
//! other, directly or round a circle. Issue 32 found `agent` ↔ `strategy` and `values` ↔ `dqn` /
//! `ddpg` in the learn crate and the experiment runner ↔ its external runs; a circle means neither
//! module can be read, tested or moved without the other, and the compiler accepts it. Read from the
//! sources: every `crate::` and `super::` path outside comments and `mod tests`, with the crate root's
//! `pub use` re-exports followed to their module. A child's use of its parent's items is not between
//! siblings. A `src/bin` file is a crate of its own and is left out.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// A module's path below its crate root (`lib.rs` is `[]`; `a.rs` and `a/mod.rs` are `["a"]`).
type ModulePath = Vec<String>;

#[test]
fn every_crates_sibling_modules_import_one_way() {
    let crates = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut read = Vec::new();
    for entry in std::fs::read_dir(&crates).unwrap() {
        let src = entry.unwrap().path().join("src");
        if !src.is_dir() {
            continue;
        }
        let modules = read_modules(&src);
        let circles = circles(&modules);
        assert!(circles.is_empty(), "{}: sibling modules import each other: {circles:#?}", src.display());
        read.push((src, modules.len()));
    }
    let learn = read.iter().find(|(src, _)| src.ends_with("learn/src")).map(|(_, n)| *n);
    assert!(read.len() >= 10 && learn > Some(20), "the crates read: {read:?}");
}

#[test]
fn a_circle_through_a_re_export_or_a_brace_group_is_found_and_a_comment_or_a_parent_is_not() {
    let modules = |files: &[(&str, &str)]| -> BTreeMap<ModulePath, String> {
        files.iter().map(|(path, text)| (module_path(path), (*text).to_owned())).collect()
    };
    let circle = modules(&[
        ("lib", "mod a; mod b; mod c;\npub use a::{Alpha, other};"),
        ("a", "use crate::b::Beta;"),
        ("b", "use crate::{c::Gamma, Other};"),
        ("c", "fn f() -> crate::Alpha { todo!() }"),
    ]);
    assert_eq!(circles(&circle), ["<root>: a → b → c → a"]);
    let one_way = modules(&[
        ("lib", "mod a; mod b;\npub struct Top;"),
        ("a", "use crate::b::Beta;\n// crate::a::x in b would close it: crate::b::y"),
        ("b", "use crate::Top;\n/// [`crate::a::Alpha`]\nfn f() {}\nmod tests {\n    use crate::a::Alpha;\n}"),
        ("b/d", "use super::Beta;\nuse crate::b::e::Epsilon;"),
        ("b/e", "use super::d::Delta;"),
    ]);
    assert_eq!(circles(&one_way), ["b: d → e → d"], "only the circle inside b");
}

fn module_path(relative: &str) -> ModulePath {
    let mut parts: ModulePath = relative.split('/').map(str::to_owned).collect();
    let root = parts.len() == 1 && parts[0] == "main";
    if root || matches!(parts.last().map(String::as_str), Some("lib" | "mod")) {
        parts.pop();
    }
    parts
}

/// Every source file under `src` by its module path; test modules in files of their own and `src/bin`
/// left out.
fn read_modules(src: &Path) -> BTreeMap<ModulePath, String> {
    let mut modules = BTreeMap::new();
    let mut folders = vec![src.to_path_buf()];
    while let Some(folder) = folders.pop() {
        for entry in std::fs::read_dir(&folder).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                if path != src.join("bin") {
                    folders.push(path);
                }
            } else if path.extension().is_some_and(|e| e == "rs") {
                let relative = path.strip_prefix(src).unwrap().with_extension("");
                let relative = relative.to_string_lossy().replace('\\', "/");
                if !relative.split('/').any(|part| part == "tests") {
                    modules.insert(module_path(&relative), std::fs::read_to_string(&path).unwrap());
                }
            }
        }
    }
    modules
}

/// The code of a file that counts: before its `mod tests {` block, without comments.
fn code(text: &str) -> String {
    let text = text.split("mod tests {").next().unwrap_or_default();
    text.lines().map(|line| line.split("//").next().unwrap_or_default()).collect::<Vec<_>>().join("\n")
}

/// Each `crate::…` and `super::…` path in `code`, as (`"crate"` or `"super"`, its segments); a brace
/// group gives one path per member.
fn paths(code: &str) -> Vec<(&'static str, Vec<String>)> {
    let mut found = Vec::new();
    for (start, _) in code.match_indices("::") {
        for keyword in ["crate", "super"] {
            let Some(before) = code[..start].strip_suffix(keyword) else { continue };
            if before.ends_with(|c: char| c.is_alphanumeric() || c == '_') {
                continue;
            }
            for path in expand(&code[start + 2..]) {
                found.push((keyword, path));
            }
        }
    }
    found
}

/// The paths that `rest` (what follows a `crate::`) names: `a::b::C`, or `a::{b::C, D}`.
fn expand(rest: &str) -> Vec<Vec<String>> {
    let mut prefix = Vec::new();
    let mut rest = rest;
    loop {
        if let Some(group) = rest.strip_prefix('{') {
            let inner = &group[..matching_brace(group)];
            return split_top_level(inner)
                .into_iter()
                .flat_map(expand)
                .map(|tail| prefix.iter().cloned().chain(tail).collect())
                .collect();
        }
        let end = rest.find(|c: char| !(c.is_alphanumeric() || c == '_')).unwrap_or(rest.len());
        if end == 0 {
            return vec![prefix];
        }
        prefix.push(rest[..end].to_owned());
        match rest[end..].strip_prefix("::") {
            Some(next) => rest = next,
            None => return vec![prefix],
        }
    }
}

/// The index of the `}` that closes a group whose `{` came just before `text`.
fn matching_brace(text: &str) -> usize {
    let mut depth = 0;
    for (i, c) in text.char_indices() {
        match c {
            '{' => depth += 1,
            '}' if depth == 0 => return i,
            '}' => depth -= 1,
            _ => {}
        }
    }
    text.len()
}

/// A group's members, split at its own commas, trimmed.
fn split_top_level(inner: &str) -> Vec<&str> {
    let (mut members, mut depth, mut from) = (Vec::new(), 0, 0);
    for (i, c) in inner.char_indices() {
        match c {
            '{' => depth += 1,
            '}' => depth -= 1,
            ',' if depth == 0 => {
                members.push(inner[from..i].trim());
                from = i + 1;
            }
            _ => {}
        }
    }
    members.push(inner[from..].trim());
    members.into_iter().filter(|m| !m.is_empty()).collect()
}

/// The crate root's re-exports of its own modules' items: item name → the module path it comes from.
fn re_exports(modules: &BTreeMap<ModulePath, String>) -> BTreeMap<String, ModulePath> {
    let root = modules.get(&Vec::new()).map(|text| code(text)).unwrap_or_default();
    let mut names = BTreeMap::new();
    for statement in root.split("pub use ").skip(1) {
        for path in expand(statement.trim_start()) {
            if let [module @ .., item] = path.as_slice()
                && module.first().is_some_and(|first| modules.contains_key(&vec![first.clone()]))
            {
                names.insert(item.clone(), module.to_vec());
            }
        }
    }
    names
}

/// Every circle among siblings, as "parent: a → b → a".
fn circles(modules: &BTreeMap<ModulePath, String>) -> Vec<String> {
    let known: BTreeSet<ModulePath> =
        modules.keys().flat_map(|path| (0..=path.len()).map(|n| path[..n].to_vec())).collect();
    let re_exported = re_exports(modules);
    // Per parent module: which of its children import which.
    let mut edges: BTreeMap<ModulePath, BTreeMap<String, BTreeSet<String>>> = BTreeMap::new();
    for (source, text) in modules {
        for (keyword, path) in paths(&code(text)) {
            let target: ModulePath = match (keyword, path.first().and_then(|first| re_exported.get(first))) {
                ("crate", Some(module)) => module.iter().chain(&path).cloned().collect(),
                ("crate", None) => path,
                _ => source[..source.len().saturating_sub(1)].iter().chain(&path).cloned().collect(),
            };
            let shared = source.iter().zip(&target).take_while(|(a, b)| a == b).count();
            if shared < source.len() && shared < target.len() && known.contains(&target[..=shared]) {
                let children = edges.entry(source[..shared].to_vec()).or_default();
                children.entry(source[shared].clone()).or_default().insert(target[shared].clone());
            }
        }
    }
    let mut found = Vec::new();
    for (parent, graph) in &edges {
        let parent = if parent.is_empty() { "<root>".to_owned() } else { parent.join("::") };
        let mut seen = BTreeSet::new();
        for start in graph.keys() {
            if let Some(circle) = circle_from(graph, start)
                && seen.insert(circle.iter().cloned().collect::<BTreeSet<_>>())
            {
                found.push(format!("{parent}: {} → {}", circle.join(" → "), circle[0]));
            }
        }
    }
    found
}

/// The shortest way from `start` back to itself, as the modules on it (`start` first).
fn circle_from(graph: &BTreeMap<String, BTreeSet<String>>, start: &str) -> Option<Vec<String>> {
    let mut came_from: BTreeMap<&str, &str> = BTreeMap::new();
    let mut frontier = vec![start];
    while !frontier.is_empty() {
        let mut next = Vec::new();
        for node in frontier {
            for to in graph.get(node).into_iter().flatten() {
                if to == start {
                    let mut circle = vec![node.to_owned()];
                    while let Some(&previous) = came_from.get(circle.last().unwrap().as_str()) {
                        circle.push(previous.to_owned());
                    }
                    circle.reverse();
                    return Some(circle);
                }
                if !came_from.contains_key(to.as_str()) {
                    came_from.insert(to, node);
                    next.push(to.as_str());
                }
            }
        }
        frontier = next;
    }
    None
}
