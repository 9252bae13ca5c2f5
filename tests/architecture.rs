//! The crate's layering, as `src/lib.rs` writes it down: every module imports only from the layers below it,
//! modules of one layer never import each other, no two files import each other (even through others),
//! and `unsafe` appears only in `gpu/`, `ffi/` and `io.rs`.
//!
//! Every `use` and every inline `crate::` / `super::` path in `src/` (test modules included; comments and
//! strings excluded; `$crate::` in macro bodies belongs to the expansion site) is resolved to the file that
//! defines the item, following `pub use` re-exports of a module's own children, which are aliases rather
//! than dependencies. The checker is tested on small synthetic trees too, so it is known to fail.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// The layers, bottom first (see `src/lib.rs`). Modules in one entry are side by side.
const LAYERS: &[&[&str]] = &[
    &["error"],
    &["log", "io"],
    &["gpu"],
    &["kernels"],
    &["field", "mesh", "face"],
    &["nn", "extract"],
    &["pipeline"],
    &["export"],
    &["ffi"],
];

/// Top-level modules (and `io.rs`) that may contain `unsafe`.
const UNSAFE_ALLOWED: &[&str] = &["gpu", "ffi", "io"];

/// One source file: its path relative to `src/` and its text.
struct Source {
    path: String,
    text: String,
}

/// A `use` or inline path found in a file: the absolute path and whether it is a `pub use`.
#[derive(Debug, Clone)]
struct Import {
    segments: Vec<String>,
    shown: String,
    public_use: bool,
}

/// Module path of a file: `lib.rs` -> [], `a.rs` / `a/mod.rs` -> [a], `a/b.rs` -> [a, b].
fn module_of(path: &str) -> Vec<String> {
    let p = path.trim_end_matches(".rs");
    let mut segs: Vec<String> = p.split('/').map(str::to_string).collect();
    if segs.last().is_some_and(|s| s == "mod" || s == "lib") {
        segs.pop();
    }
    segs
}

/// The code with comments, string and char literals blanked out (kept as spaces so offsets stay).
fn strip(src: &str) -> String {
    let b: Vec<char> = src.chars().collect();
    let mut out = String::with_capacity(src.len());
    let mut i = 0;
    let blank = |c: char| if c == '\n' { '\n' } else { ' ' };
    while i < b.len() {
        let c = b[i];
        let next = b.get(i + 1).copied().unwrap_or('\0');
        if c == '/' && next == '/' {
            while i < b.len() && b[i] != '\n' {
                out.push(' ');
                i += 1;
            }
        } else if c == '/' && next == '*' {
            let mut depth = 0;
            while i < b.len() {
                if b[i] == '/' && b.get(i + 1) == Some(&'*') {
                    depth += 1;
                    out.push_str("  ");
                    i += 2;
                } else if b[i] == '*' && b.get(i + 1) == Some(&'/') {
                    depth -= 1;
                    out.push_str("  ");
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    out.push(blank(b[i]));
                    i += 1;
                }
            }
        } else if c == 'r'
            && (next == '"' || (next == '#' && b.get(i + 2).is_some_and(|&x| x == '"' || x == '#')))
            && (i == 0 || !(b[i - 1].is_alphanumeric() || b[i - 1] == '_'))
        {
            // Raw string r"..." / r#"..."#.
            let mut j = i + 1;
            let mut hashes = 0;
            while b.get(j) == Some(&'#') {
                hashes += 1;
                j += 1;
            }
            j += 1;
            let close: String = std::iter::once('"')
                .chain(std::iter::repeat_n('#', hashes))
                .collect();
            let close: Vec<char> = close.chars().collect();
            while j < b.len()
                && b[j..]
                    .iter()
                    .take(close.len())
                    .copied()
                    .ne(close.iter().copied())
            {
                j += 1;
            }
            j = (j + close.len()).min(b.len());
            for &ch in &b[i..j] {
                out.push(blank(ch));
            }
            i = j;
        } else if c == '"' {
            out.push(' ');
            i += 1;
            while i < b.len() && b[i] != '"' {
                if b[i] == '\\' {
                    out.push(' ');
                    i += 1;
                }
                if i < b.len() {
                    out.push(blank(b[i]));
                    i += 1;
                }
            }
            out.push(' ');
            i += 1;
        } else if c == '\'' {
            // A char literal ('a', '\n', '\u{1F600}'), otherwise a lifetime.
            if next == '\\' {
                let mut j = i + 2;
                while j < b.len() && b[j] != '\'' {
                    j += 1;
                }
                for _ in i..=j.min(b.len() - 1) {
                    out.push(' ');
                }
                i = j + 1;
            } else if b.get(i + 2) == Some(&'\'') {
                out.push_str("   ");
                i += 3;
            } else {
                out.push(c);
                i += 1;
            }
        } else {
            out.push(c);
            i += 1;
        }
    }
    out
}

fn is_ident(c: char) -> bool {
    c.is_alphanumeric() || c == '_'
}

/// Expands a use tree (`a::{b, c::{d as e, *}}`) into paths.
fn expand_use(tree: &str) -> Vec<Vec<String>> {
    fn parse(t: &[char], i: &mut usize, prefix: &[String], out: &mut Vec<Vec<String>>) {
        let mut path: Vec<String> = prefix.to_vec();
        loop {
            while *i < t.len() && t[*i].is_whitespace() {
                *i += 1;
            }
            if *i >= t.len() {
                break;
            }
            if t[*i] == '{' {
                *i += 1;
                loop {
                    parse(t, i, &path, out);
                    while *i < t.len() && t[*i].is_whitespace() {
                        *i += 1;
                    }
                    if *i < t.len() && t[*i] == ',' {
                        *i += 1;
                        continue;
                    }
                    if *i < t.len() && t[*i] == '}' {
                        *i += 1;
                    }
                    break;
                }
                return;
            }
            if t[*i] == '*' {
                *i += 1;
                out.push(path);
                return;
            }
            let start = *i;
            while *i < t.len() && is_ident(t[*i]) {
                *i += 1;
            }
            let word: String = t[start..*i].iter().collect();
            if word.is_empty() {
                // A closing brace or comma of the enclosing group.
                out.push(path);
                return;
            }
            if word != "self" {
                path.push(word);
            }
            while *i < t.len() && t[*i].is_whitespace() {
                *i += 1;
            }
            if t[*i..].starts_with(&[':', ':']) {
                *i += 2;
                continue;
            }
            // `as alias`
            let rest: String = t[*i..].iter().take(3).collect();
            if rest.starts_with("as") && t.get(*i + 2).is_some_and(|c| c.is_whitespace()) {
                *i += 2;
                while *i < t.len() && t[*i].is_whitespace() {
                    *i += 1;
                }
                while *i < t.len() && is_ident(t[*i]) {
                    *i += 1;
                }
            }
            out.push(path);
            return;
        }
        if path.len() > prefix.len() {
            out.push(path);
        }
    }
    let t: Vec<char> = tree.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    parse(&t, &mut i, &[], &mut out);
    out
}

/// Makes `path` (as written in module `module`) absolute from the crate root; `None` for external crates.
/// A path starting with a child module's name is relative (2018 uniform paths).
fn absolute(
    module: &[String],
    path: &[String],
    modules: &BTreeSet<Vec<String>>,
) -> Option<Vec<String>> {
    let first = path.first()?;
    let mut child = module.to_vec();
    child.push(first.clone());
    if modules.contains(&child) {
        let mut m = module.to_vec();
        m.extend_from_slice(path);
        return Some(m);
    }
    match first.as_str() {
        "crate" => Some(path[1..].to_vec()),
        "super" | "self" => {
            let mut m = module.to_vec();
            let mut i = 0;
            while i < path.len() && (path[i] == "super" || path[i] == "self") {
                if path[i] == "super" {
                    m.pop()?;
                }
                i += 1;
            }
            m.extend_from_slice(&path[i..]);
            Some(m)
        }
        _ => None,
    }
}

/// Every import of one file, with the module path each appears in (inline `mod x { .. }` included).
fn imports(src: &Source, modules: &BTreeSet<Vec<String>>) -> Vec<Import> {
    let code = strip(&src.text);
    let chars: Vec<char> = code.chars().collect();
    let file_module = module_of(&src.path);
    let mut out = Vec::new();
    // Inline module stack: (name, brace depth at which it opened).
    let mut stack: Vec<(String, i32)> = Vec::new();
    let mut depth = 0i32;
    let mut pending_mod: Option<String> = None;
    let mut i = 0;
    let word_at = |i: usize| -> String {
        let mut j = i;
        while j < chars.len() && is_ident(chars[j]) {
            j += 1;
        }
        chars[i..j].iter().collect()
    };
    while i < chars.len() {
        let c = chars[i];
        let prev = if i == 0 { ' ' } else { chars[i - 1] };
        if c == '{' {
            depth += 1;
            if let Some(m) = pending_mod.take() {
                stack.push((m, depth));
            }
            i += 1;
            continue;
        }
        if c == '}' {
            if stack.last().is_some_and(|(_, d)| *d == depth) {
                stack.pop();
            }
            depth -= 1;
            i += 1;
            continue;
        }
        if c == ';' {
            pending_mod = None;
        }
        if !is_ident(c) || is_ident(prev) || prev == '$' {
            i += 1;
            continue;
        }
        let w = word_at(i);
        let module: Vec<String> = file_module
            .iter()
            .cloned()
            .chain(stack.iter().map(|(m, _)| m.clone()))
            .collect();
        if w == "mod" {
            let mut j = i + 3;
            while j < chars.len() && chars[j].is_whitespace() {
                j += 1;
            }
            pending_mod = Some(word_at(j));
            i = j;
            continue;
        }
        if w == "use" {
            // `pub use` / `pub(crate) use`: look back for `pub`.
            let before: String = chars[..i].iter().collect();
            let before = before.trim_end();
            let public_use =
                before.ends_with("pub") || before.ends_with(')') && before.contains("pub(");
            let end = chars[i..]
                .iter()
                .position(|&c| c == ';')
                .map_or(chars.len(), |p| i + p);
            let tree: String = chars[i + 3..end].iter().collect();
            for p in expand_use(&tree) {
                if let Some(abs) = absolute(&module, &p, modules) {
                    out.push(Import {
                        shown: format!("use {}", p.join("::")),
                        segments: abs,
                        public_use,
                    });
                }
            }
            i = end;
            continue;
        }
        if w == "crate" || w == "super" {
            // An inline path: crate::a::b or super::a::b.
            let mut segs = vec![w.clone()];
            let mut j = i + w.len();
            while chars[j..].starts_with(&[':', ':']) {
                j += 2;
                let s = word_at(j);
                if s.is_empty() {
                    break;
                }
                j += s.len();
                segs.push(s);
            }
            if segs.len() > 1 {
                if let Some(abs) = absolute(&module, &segs, modules) {
                    out.push(Import {
                        shown: segs.join("::"),
                        segments: abs,
                        public_use: false,
                    });
                }
            }
            i = j;
            continue;
        }
        i += w.len();
    }
    out
}

/// Module paths of the files (inline modules are found while scanning).
fn module_set(sources: &[Source]) -> BTreeSet<Vec<String>> {
    sources.iter().map(|s| module_of(&s.path)).collect()
}

/// The source tree: files by module path, re-exports and exported macros.
struct Tree<'a> {
    files: BTreeMap<Vec<String>, &'a Source>,
    /// Per module file: name -> absolute path it re-exports (`pub use`).
    reexports: BTreeMap<Vec<String>, BTreeMap<String, Vec<String>>>,
    /// `#[macro_export]` macros (crate-root items) -> defining module.
    macros: BTreeMap<String, Vec<String>>,
}

impl<'a> Tree<'a> {
    fn new(sources: &'a [Source]) -> Tree<'a> {
        let modules = module_set(sources);
        let mut files = BTreeMap::new();
        let mut reexports = BTreeMap::new();
        let mut macros = BTreeMap::new();
        for s in sources {
            let m = module_of(&s.path);
            let mut re = BTreeMap::new();
            for imp in imports(s, &modules).into_iter().filter(|i| i.public_use) {
                if let Some(name) = imp.segments.last() {
                    re.insert(name.clone(), imp.segments.clone());
                }
            }
            reexports.insert(m.clone(), re);
            let code = strip(&s.text);
            let mut rest = code.as_str();
            while let Some(p) = rest.find("macro_rules!") {
                rest = &rest[p + 12..];
                let name: String = rest
                    .trim_start()
                    .chars()
                    .take_while(|&c| is_ident(c))
                    .collect();
                macros.insert(name, m.clone());
            }
            files.insert(m, s);
        }
        Tree {
            files,
            reexports,
            macros,
        }
    }

    /// The module file that defines `path`'s item, following re-exports.
    fn resolve(&self, path: &[String], hops: usize) -> Option<Vec<String>> {
        let mut cur: Vec<String> = Vec::new();
        let mut k = 0;
        while k < path.len() {
            let mut next = cur.clone();
            next.push(path[k].clone());
            if self.files.contains_key(&next) {
                cur = next;
                k += 1;
            } else {
                break;
            }
        }
        if k < path.len() && hops < 8 {
            if let Some(target) = self.reexports.get(&cur).and_then(|r| r.get(&path[k])) {
                let mut t = target.clone();
                t.extend_from_slice(&path[k + 1..]);
                return self.resolve(&t, hops + 1);
            }
            if cur.is_empty() {
                if let Some(m) = self.macros.get(&path[k]) {
                    return Some(m.clone());
                }
            }
        }
        Some(cur)
    }

    /// The top-level module `path` belongs to, as written (re-exports of the crate root followed).
    fn top(&self, path: &[String]) -> Option<String> {
        let first = path.first()?;
        if self.files.contains_key(&vec![first.clone()]) {
            return Some(first.clone());
        }
        self.resolve(path, 0)?.first().cloned()
    }
}

fn layer_of(module: &str) -> Option<usize> {
    LAYERS.iter().position(|l| l.contains(&module))
}

/// Every violation in `sources`: imports that run up the layers or across one layer, import loops between
/// files, modules missing from the layer list, and `unsafe` outside the allowed modules.
fn check(sources: &[Source]) -> Vec<String> {
    let tree = Tree::new(sources);
    let modules = module_set(sources);
    let mut problems = Vec::new();
    let mut edges: BTreeMap<Vec<String>, BTreeMap<Vec<String>, String>> = BTreeMap::new();
    for s in sources {
        let m = module_of(&s.path);
        let Some(top) = m.first().cloned() else {
            continue; // lib.rs: the module list
        };
        let Some(mine) = layer_of(&top) else {
            problems.push(format!(
                "src/{}: module `{top}` is not in the layer list (src/lib.rs, tests/architecture.rs)",
                s.path
            ));
            continue;
        };
        if !UNSAFE_ALLOWED.contains(&top.as_str()) {
            let code = strip(&s.text);
            let has_unsafe = code.match_indices("unsafe").any(|(p, _)| {
                let before = code[..p].chars().last().unwrap_or(' ');
                let after = code[p + 6..].chars().next().unwrap_or(' ');
                !is_ident(before) && !is_ident(after)
            });
            if has_unsafe {
                problems.push(format!(
                    "src/{}: `unsafe` outside gpu/, ffi/ and io.rs",
                    s.path
                ));
            }
        }
        for imp in imports(s, &modules) {
            let Some(target_top) = tree.top(&imp.segments) else {
                continue;
            };
            if target_top != top {
                match layer_of(&target_top) {
                    Some(theirs) if theirs < mine => {}
                    Some(theirs) if theirs == mine => problems.push(format!(
                        "src/{}: `{}` imports {target_top} from {top}, which sits beside it in layer {}",
                        s.path,
                        imp.shown,
                        mine + 1
                    )),
                    Some(theirs) => problems.push(format!(
                        "src/{}: `{}` imports {target_top} (layer {}) from {top} (layer {}): up the list",
                        s.path,
                        imp.shown,
                        theirs + 1,
                        mine + 1
                    )),
                    None => {}
                }
            }
            // A module file re-exporting its own descendants is an alias, not a dependency.
            let own_child =
                imp.public_use && imp.segments.starts_with(&m) && imp.segments.len() > m.len();
            if own_child {
                continue;
            }
            if let Some(target) = tree.resolve(&imp.segments, 0) {
                if target != m && !target.is_empty() {
                    edges
                        .entry(m.clone())
                        .or_default()
                        .entry(target)
                        .or_insert(imp.shown.clone());
                }
            }
        }
    }
    problems.extend(loops(&edges, &tree));
    problems
}

fn file_of(tree: &Tree<'_>, m: &[String]) -> String {
    tree.files
        .get(m)
        .map(|s| format!("src/{}", s.path))
        .unwrap_or_else(|| m.join("::"))
}

/// Import loops between files (strongly connected components of more than one file), each named with the
/// imports that close it.
fn loops(
    edges: &BTreeMap<Vec<String>, BTreeMap<Vec<String>, String>>,
    tree: &Tree<'_>,
) -> Vec<String> {
    let nodes: BTreeSet<Vec<String>> = edges
        .iter()
        .flat_map(|(a, bs)| std::iter::once(a.clone()).chain(bs.keys().cloned()))
        .collect();
    let mut problems = Vec::new();
    let mut reported: BTreeSet<BTreeSet<Vec<String>>> = BTreeSet::new();
    for start in &nodes {
        // Shortest cycle through `start` by breadth-first search.
        let mut prev: BTreeMap<Vec<String>, Vec<String>> = BTreeMap::new();
        let mut queue = std::collections::VecDeque::new();
        queue.push_back(start.clone());
        let mut found = None;
        while let Some(n) = queue.pop_front() {
            for next in edges.get(&n).map(|e| e.keys()).into_iter().flatten() {
                if next == start {
                    found = Some(n.clone());
                    break;
                }
                if !prev.contains_key(next) {
                    prev.insert(next.clone(), n.clone());
                    queue.push_back(next.clone());
                }
            }
            if found.is_some() {
                break;
            }
        }
        let Some(last) = found else { continue };
        let mut cycle = vec![last.clone()];
        let mut cur = last;
        while &cur != start {
            cur = prev[&cur].clone();
            cycle.push(cur.clone());
        }
        cycle.reverse();
        let set: BTreeSet<Vec<String>> = cycle.iter().cloned().collect();
        if !reported.insert(set) {
            continue;
        }
        let mut steps = Vec::new();
        for (k, a) in cycle.iter().enumerate() {
            let b = &cycle[(k + 1) % cycle.len()];
            steps.push(format!("{} (`{}`)", file_of(tree, a), edges[a][b]));
        }
        problems.push(format!(
            "import loop: {} -> back to {}",
            steps.join(" -> "),
            file_of(tree, start)
        ));
    }
    problems
}

fn read_tree(dir: &Path, rel: &str, out: &mut Vec<Source>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .flatten()
        .collect();
    entries.sort_by_key(|e| e.file_name());
    for e in entries {
        let name = e.file_name().to_string_lossy().to_string();
        let path = if rel.is_empty() {
            name.clone()
        } else {
            format!("{rel}/{name}")
        };
        if e.path().is_dir() {
            if path == "bin" {
                continue; // a separate crate on top of the library
            }
            read_tree(&e.path(), &path, out);
        } else if name.ends_with(".rs") {
            out.push(Source {
                text: std::fs::read_to_string(e.path()).unwrap(),
                path,
            });
        }
    }
}

#[test]
fn src_imports_only_down_the_layers_without_loops() {
    let mut sources = Vec::new();
    read_tree(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("src"),
        "",
        &mut sources,
    );
    assert!(
        sources.len() > 50,
        "only {} files under src/",
        sources.len()
    );
    let modules = module_set(&sources);
    let n_imports: usize = sources.iter().map(|s| imports(s, &modules).len()).sum();
    assert!(
        n_imports > 300,
        "only {n_imports} imports found: the parser is broken"
    );
    let problems = check(&sources);
    assert!(
        problems.is_empty(),
        "{} layering problem(s):\n{}",
        problems.len(),
        problems.join("\n")
    );
}

#[test]
fn lib_rs_lists_the_same_layers() {
    let lib = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/src/lib.rs")).unwrap();
    for (k, layer) in LAYERS.iter().enumerate() {
        let line = lib
            .lines()
            .find(|l| l.trim_start().starts_with(&format!("//! {}. ", k + 1)))
            .unwrap_or_else(|| panic!("src/lib.rs does not list layer {}", k + 1));
        for m in *layer {
            assert!(
                line.contains(&format!("[`{m}`]")),
                "src/lib.rs layer {} line does not name `{m}`: {line}",
                k + 1
            );
        }
    }
}

fn src(path: &str, text: &str) -> Source {
    Source {
        path: path.to_string(),
        text: text.to_string(),
    }
}

#[test]
fn checker_finds_an_upward_import_and_names_it() {
    let tree = [
        src("lib.rs", "pub mod gpu;\npub mod nn;\npub mod kernels;\n"),
        src("gpu/mod.rs", "pub mod device;\npub use device::Gpu;\n"),
        src("gpu/device.rs", "pub struct Gpu;\n"),
        src("nn/mod.rs", "pub struct Tensor;\n"),
        src(
            "kernels/mod.rs",
            "use crate::gpu::Gpu;\n// use crate::nn::Nothing;\nfn f() { let s = \"crate::nn::X\"; crate::nn::Tensor; }\n",
        ),
    ];
    let p = check(&tree);
    assert_eq!(p.len(), 1, "{p:?}");
    assert!(
        p[0].contains("src/kernels/mod.rs")
            && p[0].contains("crate::nn::Tensor")
            && p[0].contains("up the list"),
        "{p:?}"
    );
}

#[test]
fn checker_finds_a_loop_and_sideways_import() {
    let tree = [
        src("lib.rs", "pub mod extract;\npub mod nn;\n"),
        src("extract/mod.rs", "pub mod a;\npub mod b;\npub use a::A;\n"),
        src("extract/a.rs", "use super::b::B;\npub struct A;\n"),
        src(
            "extract/b.rs",
            "pub struct B;\nmod tests { use super::super::A; }\n",
        ),
        src("nn/mod.rs", "use crate::extract::{self, A};\n"),
    ];
    let p = check(&tree);
    assert!(
        p.iter().any(|s| s.starts_with("import loop:")
            && s.contains("src/extract/a.rs")
            && s.contains("src/extract/b.rs")),
        "{p:?}"
    );
    assert!(
        p.iter()
            .any(|s| s.contains("src/nn/mod.rs") && s.contains("beside it")),
        "{p:?}"
    );
}

#[test]
fn checker_finds_unsafe_outside_the_allowed_modules() {
    let tree = [
        src("lib.rs", "pub mod nn;\npub mod gpu;\n"),
        src("nn/mod.rs", "fn f(p: *const u8) -> u8 { unsafe { *p } }\n"),
        src(
            "gpu/mod.rs",
            "fn g(p: *const u8) -> u8 { unsafe { *p } } // unsafe_fine\n",
        ),
    ];
    let p = check(&tree);
    assert_eq!(p.len(), 1, "{p:?}");
    assert!(
        p[0].contains("src/nn/mod.rs") && p[0].contains("unsafe"),
        "{p:?}"
    );
}

#[test]
fn use_trees_expand() {
    let got = expand_use(" crate::a::{b, c::{d as e, *}, self}");
    let want: Vec<Vec<String>> = [
        vec!["crate", "a", "b"],
        vec!["crate", "a", "c", "d"],
        vec!["crate", "a", "c"],
        vec!["crate", "a"],
    ]
    .iter()
    .map(|v| v.iter().map(|s| s.to_string()).collect())
    .collect();
    assert_eq!(got, want);
}

/// Names of `fn`s in the test files, and the test files' text.
fn test_sources() -> (Vec<String>, String) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests");
    let mut fns = Vec::new();
    let mut text = String::new();
    for e in std::fs::read_dir(&dir).unwrap().flatten() {
        if e.path().extension().is_some_and(|x| x == "rs") {
            let t = std::fs::read_to_string(e.path()).unwrap();
            for l in t.lines() {
                if let Some(rest) = l.trim_start().strip_prefix("fn ") {
                    fns.push(rest.chars().take_while(|&c| is_ident(c)).collect());
                }
            }
            text.push_str(&t);
        }
    }
    (fns, text)
}

#[test]
fn every_kernel_has_one_name_everywhere() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut kernels: Vec<(String, String)> = Vec::new(); // (kernel, base)
    for e in std::fs::read_dir(root.join("shaders")).unwrap().flatten() {
        let p = e.path();
        if p.extension().is_some_and(|x| x == "wgsl") {
            let k = p.file_stem().unwrap().to_string_lossy().to_string();
            kernels.push((k.clone(), k));
        }
    }
    // Generated variants: `name: "<base>"` (a template's f32 variant keeps the kernel's name),
    // `"<base>_f16"` (f16 weights) or `"<base>_broadcast..."` in the permutation list.
    let variants = std::fs::read_to_string(root.join("src/kernels/variants.rs")).unwrap();
    for l in variants.lines() {
        if let Some(rest) = l.trim().strip_prefix("name: \"") {
            let name: String = rest.chars().take_while(|&c| c != '"').collect();
            let base = name.split("_broadcast").next().unwrap_or(&name);
            let base = base.strip_suffix("_f16").unwrap_or(base).to_string();
            let plain = root.join(format!("shaders/templates/{name}.wgsl")).exists();
            assert!(
                base != name || plain,
                "variant {name} is not named <kernel>_broadcast or <kernel>_f16, nor after its template"
            );
            kernels.push((name, base));
        }
    }
    kernels.sort();
    kernels.dedup();
    assert!(kernels.len() >= 20, "{kernels:?}");
    let (fns, text) = test_sources();
    let mut problems = Vec::new();
    for (k, base) in &kernels {
        for want in [
            format!("src/kernels/{base}.rs"),
            format!("src/kernels/cpu/{base}.rs"),
        ] {
            if !root.join(&want).exists() {
                problems.push(format!("kernel {k}: no {want}"));
            }
        }
        if k == base {
            if !fns.iter().any(|f| f.contains(k.as_str())) {
                problems.push(format!("kernel {k}: no test function in tests/ names it"));
            }
        } else if !text.contains(k.as_str()) {
            problems.push(format!("kernel {k}: no test in tests/ names it"));
        }
        let host = std::fs::read_to_string(root.join(format!("src/kernels/{base}.rs")))
            .unwrap_or_default();
        if !host.contains(&format!("{k}::"))
            && !host.contains(&format!("{}.", k.to_uppercase()))
            && k == base
        {
            problems.push(format!(
                "kernel {k}: src/kernels/{base}.rs never records `{k}::<entry>`"
            ));
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}
