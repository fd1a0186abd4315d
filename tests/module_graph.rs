//! The import graph of `src/` has no loop: neither between its modules (the
//! folders `src/*/`) nor between the files of one module.
//!
//! Every `src/**/*.rs` is read as tokens (comments, strings and char literals
//! dropped), and every path that starts with `crate`, `$crate`, `super` or
//! `self` — in `use` trees (nested groups included) and in code — is resolved
//! against the file's place (inline `mod tests { .. }` blocks count, so
//! `super::super::x` in a test block names the module's file `x`). A path
//! `crate::M::..` from module `N` is the edge `N → M`. A path to a file `f` of
//! the same module is the edge `file → f`; a name that the module's `mod.rs`
//! re-exports (`pub use f::Item`) is followed to the file it comes from, so a
//! re-export does not hide a loop. `mod.rs` is a node of its module's file
//! graph too: its own imports of the module's files (re-exports aside) are
//! edges from it, and a file that uses an item defined in `mod.rs` has an edge
//! to it. `main.rs` is a separate crate and `lib.rs` only declares modules.
//!
//! The layering the modules follow (imports run down, never up) is checked
//! too: see `LAYERS`.
//!
//! Standalone: `rustc --edition 2021 --test tests/module_graph.rs` and run
//! the binary in the repository root.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Ident(String),
    /// `::`
    Path,
    Punct(char),
}

/// Tokens with their line numbers; comments, strings and char literals are
/// dropped (numbers come out as identifiers, which is harmless here).
fn tokenize(src: &str) -> Vec<(Tok, usize)> {
    let c: Vec<char> = src.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    let mut line = 1;
    let is_ident = |ch: char| ch.is_alphanumeric() || ch == '_';
    while i < c.len() {
        let ch = c[i];
        if ch == '\n' {
            line += 1;
            i += 1;
        } else if ch.is_whitespace() {
            i += 1;
        } else if ch == '/' && c.get(i + 1) == Some(&'/') {
            while i < c.len() && c[i] != '\n' {
                i += 1;
            }
        } else if ch == '/' && c.get(i + 1) == Some(&'*') {
            let mut depth = 0;
            while i < c.len() {
                if c[i] == '/' && c.get(i + 1) == Some(&'*') {
                    depth += 1;
                    i += 2;
                } else if c[i] == '*' && c.get(i + 1) == Some(&'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    if c[i] == '\n' {
                        line += 1;
                    }
                    i += 1;
                }
            }
        } else if ch == '"' {
            i += 1;
            while i < c.len() && c[i] != '"' {
                if c[i] == '\\' {
                    i += 1;
                }
                if i < c.len() && c[i] == '\n' {
                    line += 1;
                }
                i += 1;
            }
            i += 1;
        } else if (ch == 'r' || (ch == 'b' && c.get(i + 1) == Some(&'r'))) && {
            let mut j = i + if ch == 'b' { 2 } else { 1 };
            while c.get(j) == Some(&'#') {
                j += 1;
            }
            c.get(j) == Some(&'"') && (i == 0 || !is_ident(c[i - 1]))
        } {
            // raw string r"..", r#".."#, br#".."#
            let mut j = i + if ch == 'b' { 2 } else { 1 };
            let mut hashes = 0;
            while c[j] == '#' {
                hashes += 1;
                j += 1;
            }
            j += 1;
            loop {
                if j >= c.len() {
                    break;
                }
                if c[j] == '"' && (0..hashes).all(|k| c.get(j + 1 + k) == Some(&'#')) {
                    j += 1 + hashes;
                    break;
                }
                if c[j] == '\n' {
                    line += 1;
                }
                j += 1;
            }
            i = j;
        } else if ch == '\'' {
            // a char literal ('x', '\n', '\u{..}', '\'') or a lifetime ('a)
            if c.get(i + 1) == Some(&'\\') {
                i += 2;
                while i < c.len() && c[i] != '\'' {
                    i += 1;
                }
                i += 1;
            } else if c.get(i + 2) == Some(&'\'') {
                i += 3;
            } else {
                i += 1; // lifetime: its name is read as an identifier
            }
        } else if is_ident(ch) {
            let s = i;
            while i < c.len() && is_ident(c[i]) {
                i += 1;
            }
            let word: String = c[s..i].iter().collect();
            // b"..": a byte string; b'x': a byte
            if word == "b" && i < c.len() && (c[i] == '"' || c[i] == '\'') {
                continue;
            }
            out.push((Tok::Ident(word), line));
        } else if ch == ':' && c.get(i + 1) == Some(&':') {
            out.push((Tok::Path, line));
            i += 2;
        } else {
            out.push((Tok::Punct(ch), line));
            i += 1;
        }
    }
    out
}

/// One `src/` file: its module path (`["exp", "pretrain"]`, `["exp"]` for
/// `exp/mod.rs`) and tokens.
struct SrcFile {
    rel: String,
    base: Vec<String>,
    toks: Vec<(Tok, usize)>,
}

/// A path found in a file: where it was written (scope), whether in a
/// `pub use` of a `mod.rs` at its top (a re-export), and its segments.
struct Found {
    scope: Vec<String>,
    segs: Vec<String>,
    line: usize,
    reexport: Option<String>,
}

fn ident(t: Option<&(Tok, usize)>) -> Option<&str> {
    match t {
        Some((Tok::Ident(s), _)) => Some(s),
        _ => None,
    }
}

/// Parses one use tree at `*i`, pushing each full path (with its bound name,
/// `None` for a glob) to `out`.
fn use_tree(
    t: &[(Tok, usize)],
    i: &mut usize,
    prefix: Vec<String>,
    out: &mut Vec<(Vec<String>, Option<String>, usize)>,
) {
    let mut segs = prefix;
    if t.get(*i).map(|x| &x.0) == Some(&Tok::Path) {
        *i += 1; // `use ::std::..`
    }
    loop {
        match t.get(*i) {
            Some((Tok::Ident(s), line)) => {
                let line = *line;
                segs.push(s.clone());
                *i += 1;
                if t.get(*i).map(|x| &x.0) == Some(&Tok::Path) {
                    *i += 1;
                    continue;
                }
                let mut name = s.clone();
                if ident(t.get(*i)) == Some("as") {
                    name = ident(t.get(*i + 1)).unwrap_or("_").to_string();
                    *i += 2;
                }
                if s == "self" && segs.len() > 1 {
                    // `use a::b::{self}`, `use a::b::{self as c}`
                    segs.pop();
                    if name == "self" {
                        name = segs.last().cloned().unwrap_or_default();
                    }
                }
                out.push((segs, Some(name), line));
                return;
            }
            Some((Tok::Punct('*'), line)) => {
                out.push((segs, None, *line));
                *i += 1;
                return;
            }
            Some((Tok::Punct('{'), _)) => {
                *i += 1;
                loop {
                    match t.get(*i) {
                        Some((Tok::Punct('}'), _)) => {
                            *i += 1;
                            return;
                        }
                        Some((Tok::Punct(','), _)) => *i += 1,
                        None => return,
                        _ => use_tree(t, i, segs.clone(), out),
                    }
                }
            }
            _ => return,
        }
    }
}

fn is_root(s: &str) -> bool {
    matches!(s, "crate" | "super" | "self")
}

/// All paths that start at `crate`, `$crate`, `super` or `self`, and (in a
/// `mod.rs`) the `use` paths that start at one of the module's files.
fn paths(f: &SrcFile, files: &BTreeSet<String>) -> Vec<Found> {
    let t = &f.toks;
    let is_mod_rs = f.rel.ends_with("mod.rs");
    let mut out = Vec::new();
    let mut depth = 0usize;
    let mut mods: Vec<(String, usize)> = Vec::new();
    let mut pending_mod: Option<String> = None;
    let mut i = 0;
    while i < t.len() {
        let scope = || {
            let mut s = f.base.clone();
            s.extend(mods.iter().map(|m| m.0.clone()));
            s
        };
        match &t[i].0 {
            Tok::Punct('{') => {
                depth += 1;
                if let Some(m) = pending_mod.take() {
                    mods.push((m, depth));
                }
                i += 1;
            }
            Tok::Punct('}') => {
                if mods.last().map(|m| m.1) == Some(depth) {
                    mods.pop();
                }
                depth = depth.saturating_sub(1);
                i += 1;
            }
            Tok::Punct(';') => {
                pending_mod = None;
                i += 1;
            }
            Tok::Ident(k) if k == "mod" => {
                if let Some(name) = ident(t.get(i + 1)) {
                    pending_mod = Some(name.to_string());
                }
                i += 1;
            }
            Tok::Ident(k) if k == "use" => {
                let reexport_pos = i >= 1 && {
                    // `pub use`, `pub(crate) use`
                    let mut j = i - 1;
                    if t[j].0 == Tok::Punct(')') {
                        while j > 0 && t[j].0 != Tok::Punct('(') {
                            j -= 1;
                        }
                        j = j.saturating_sub(1);
                    }
                    ident(t.get(j)) == Some("pub")
                };
                let top = mods.is_empty() && depth == 0;
                let sc = scope();
                i += 1;
                let mut trees = Vec::new();
                use_tree(t, &mut i, Vec::new(), &mut trees);
                for (segs, name, line) in trees {
                    let first = segs.first().map(String::as_str).unwrap_or("");
                    let relative_child = is_mod_rs && top && files.contains(first);
                    if !(is_root(first) || relative_child) {
                        continue;
                    }
                    let segs = if relative_child {
                        std::iter::once("self".to_string()).chain(segs).collect()
                    } else {
                        segs
                    };
                    let reexport = if is_mod_rs && top && reexport_pos {
                        Some(name.unwrap_or_else(|| "*".to_string()))
                    } else {
                        None
                    };
                    out.push(Found {
                        scope: sc.clone(),
                        segs,
                        line,
                        reexport,
                    });
                }
            }
            Tok::Ident(k) if is_root(k) && t.get(i + 1).map(|x| &x.0) == Some(&Tok::Path) => {
                let prev = if i > 0 { Some(&t[i - 1].0) } else { None };
                if prev == Some(&Tok::Path) || prev == Some(&Tok::Ident("in".into())) {
                    i += 1;
                    continue;
                }
                let line = t[i].1;
                let mut segs = vec![k.clone()];
                let mut j = i + 1;
                while t.get(j).map(|x| &x.0) == Some(&Tok::Path) {
                    match ident(t.get(j + 1)) {
                        Some(s) => segs.push(s.to_string()),
                        None => break,
                    }
                    j += 2;
                }
                out.push(Found {
                    scope: scope(),
                    segs,
                    line,
                    reexport: None,
                });
                i = j;
            }
            _ => i += 1,
        }
    }
    out
}

/// The absolute path (from the crate root) that `segs`, written in `scope`,
/// names.
fn absolute(scope: &[String], segs: &[String]) -> Vec<String> {
    let mut s: Vec<String> = scope.to_vec();
    let mut rest = segs;
    match segs.first().map(String::as_str) {
        Some("crate") => {
            s.clear();
            rest = &segs[1..];
        }
        Some("self") => rest = &segs[1..],
        _ => {}
    }
    while rest.first().map(String::as_str) == Some("super") {
        s.pop();
        rest = &rest[1..];
    }
    while rest.first().map(String::as_str) == Some("self") {
        rest = &rest[1..];
    }
    s.extend(rest.iter().cloned());
    s
}

struct Graphs {
    /// module → module, with one place that makes each edge
    modules: BTreeMap<String, BTreeMap<String, String>>,
    /// per module: file → file
    files: BTreeMap<String, BTreeMap<String, BTreeMap<String, String>>>,
}

fn src_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            src_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

fn graphs(root: &Path) -> Graphs {
    let src = root.join("src");
    let mut all = Vec::new();
    src_files(&src, &mut all);
    all.sort();
    let mut files = Vec::new();
    // module → its files (without mod.rs)
    let mut members: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for p in &all {
        let rel = p
            .strip_prefix(&src)
            .unwrap()
            .to_string_lossy()
            .replace('\\', "/");
        if rel == "main.rs" || rel == "lib.rs" {
            continue;
        }
        let mut base: Vec<String> = rel
            .trim_end_matches(".rs")
            .split('/')
            .map(String::from)
            .collect();
        assert!(
            base.len() >= 2,
            "src/{rel}: a module of src/ is a folder (src/NAME/mod.rs)"
        );
        assert!(
            base.len() == 2,
            "src/{rel}: a folder inside a module; extend tests/module_graph.rs for it"
        );
        if base.last().map(String::as_str) == Some("mod") {
            base.pop();
        } else {
            members
                .entry(base[0].clone())
                .or_default()
                .insert(base[1].clone());
        }
        members.entry(base[0].clone()).or_default();
        let text = fs::read_to_string(p).unwrap();
        files.push(SrcFile {
            rel: format!("src/{rel}"),
            base,
            toks: tokenize(&text),
        });
    }
    let no_files = BTreeSet::new();
    let found: Vec<(usize, Vec<Found>)> = files
        .iter()
        .enumerate()
        .map(|(k, f)| (k, paths(f, members.get(&f.base[0]).unwrap_or(&no_files))))
        .collect();
    // per module: re-exported name of mod.rs → absolute path
    let mut reexports: BTreeMap<String, BTreeMap<String, Vec<String>>> = BTreeMap::new();
    for (k, fs_) in &found {
        let f = &files[*k];
        for p in fs_ {
            if let Some(name) = &p.reexport {
                assert!(
                    name != "*",
                    "{}:{}: a glob re-export (`pub use ..::*`) hides the import graph; name the items",
                    f.rel,
                    p.line
                );
                reexports
                    .entry(f.base[0].clone())
                    .or_default()
                    .insert(name.clone(), absolute(&p.scope, &p.segs));
            }
        }
    }
    let mut g = Graphs {
        modules: BTreeMap::new(),
        files: BTreeMap::new(),
    };
    for m in members.keys() {
        g.modules.entry(m.clone()).or_default();
        let fg = g.files.entry(m.clone()).or_default();
        fg.entry("mod".into()).or_default();
        for f in &members[m] {
            fg.entry(f.clone()).or_default();
        }
    }
    for (k, fs_) in &found {
        let f = &files[*k];
        let from_mod = &f.base[0];
        let from_file = f.base.get(1).cloned().unwrap_or_else(|| "mod".into());
        for p in fs_ {
            let abs = absolute(&p.scope, &p.segs);
            let Some(to_mod) = abs.first() else { continue };
            let at = format!("{}:{}: {}", f.rel, p.line, p.segs.join("::"));
            if to_mod != from_mod {
                if members.contains_key(to_mod) {
                    g.modules
                        .get_mut(from_mod)
                        .unwrap()
                        .entry(to_mod.clone())
                        .or_insert(at);
                }
                continue;
            }
            if p.reexport.is_some() {
                continue; // followed where the name is used
            }
            // a path inside the own module: to which file?
            let mut target = abs.get(1).cloned();
            let mut seen = 0;
            while let Some(name) = target.clone() {
                if members[from_mod].contains(&name) {
                    break;
                }
                match reexports.get(from_mod).and_then(|r| r.get(&name)) {
                    Some(to) if to.first() == Some(from_mod) && seen < 8 => {
                        target = to.get(1).cloned();
                        seen += 1;
                    }
                    // an item of mod.rs itself, or one re-exported from
                    // another module
                    _ => {
                        target = Some("mod".into());
                        break;
                    }
                }
            }
            // `use super::*` in a file: the items of mod.rs
            let to_file = target.unwrap_or_else(|| "mod".into());
            if to_file != from_file {
                g.files
                    .get_mut(from_mod)
                    .unwrap()
                    .entry(from_file.clone())
                    .or_default()
                    .entry(to_file)
                    .or_insert(at);
            }
        }
    }
    g
}

/// The loops of a graph: for each strongly connected component with more
/// than one node, one cycle through it, with the place of each edge.
fn cycles(g: &BTreeMap<String, BTreeMap<String, String>>) -> Vec<String> {
    // Tarjan
    struct St<'a> {
        g: &'a BTreeMap<String, BTreeMap<String, String>>,
        idx: BTreeMap<&'a str, usize>,
        low: BTreeMap<&'a str, usize>,
        on: BTreeSet<&'a str>,
        stack: Vec<&'a str>,
        comps: Vec<Vec<&'a str>>,
    }
    fn visit<'a>(s: &mut St<'a>, v: &'a str) {
        let n = s.idx.len();
        s.idx.insert(v, n);
        s.low.insert(v, n);
        s.stack.push(v);
        s.on.insert(v);
        let g = s.g;
        for w in g.get(v).into_iter().flat_map(|e| e.keys()) {
            let w = w.as_str();
            if !s.idx.contains_key(w) {
                visit(s, w);
                let lw = s.low[w];
                let lv = s.low.get_mut(v).unwrap();
                *lv = (*lv).min(lw);
            } else if s.on.contains(w) {
                let iw = s.idx[w];
                let lv = s.low.get_mut(v).unwrap();
                *lv = (*lv).min(iw);
            }
        }
        if s.low[v] == s.idx[v] {
            let mut comp = Vec::new();
            loop {
                let w = s.stack.pop().unwrap();
                s.on.remove(w);
                comp.push(w);
                if w == v {
                    break;
                }
            }
            s.comps.push(comp);
        }
    }
    let mut s = St {
        g,
        idx: BTreeMap::new(),
        low: BTreeMap::new(),
        on: BTreeSet::new(),
        stack: Vec::new(),
        comps: Vec::new(),
    };
    for v in g.keys() {
        if !s.idx.contains_key(v.as_str()) {
            visit(&mut s, v);
        }
    }
    let mut out = Vec::new();
    for comp in s.comps.iter().filter(|c| c.len() > 1) {
        let inside: BTreeSet<&str> = comp.iter().copied().collect();
        let start = *inside.iter().next().unwrap();
        // shortest way back to start (BFS inside the component)
        let mut prev: BTreeMap<&str, &str> = BTreeMap::new();
        let mut queue = std::collections::VecDeque::from([start]);
        let mut back = None;
        'bfs: while let Some(v) = queue.pop_front() {
            for w in g[v].keys() {
                let w = w.as_str();
                if w == start {
                    back = Some(v);
                    break 'bfs;
                }
                if inside.contains(w) && !prev.contains_key(w) {
                    prev.insert(w, v);
                    queue.push_back(w);
                }
            }
        }
        let mut cyc = vec![back.unwrap()];
        while let Some(p) = prev.get(cyc.last().unwrap()) {
            cyc.push(p);
        }
        cyc.reverse();
        cyc.push(start);
        let mut text = format!(
            "{} (all of {{{}}})",
            cyc.join(" -> "),
            comp.iter().rev().copied().collect::<Vec<_>>().join(", ")
        );
        for w in cyc.windows(2) {
            text += &format!("\n      {} -> {}: {}", w[0], w[1], g[w[0]][w[1]]);
        }
        out.push(text);
    }
    out
}

fn root() -> PathBuf {
    PathBuf::from(option_env!("CARGO_MANIFEST_DIR").unwrap_or("."))
}

#[test]
fn modules_import_each_other_without_a_loop() {
    let g = graphs(&root());
    assert!(g.modules.len() > 5, "no modules found under src/");
    let c = cycles(&g.modules);
    assert!(
        c.is_empty(),
        "the modules of src/ import each other in a loop:\n  {}",
        c.join("\n  ")
    );
}

#[test]
fn files_of_each_module_import_each_other_without_a_loop() {
    let g = graphs(&root());
    let mut all = Vec::new();
    for (m, fg) in &g.files {
        for c in cycles(fg) {
            all.push(format!("{m}: {c}"));
        }
    }
    assert!(
        all.is_empty(),
        "files of a module of src/ import each other in a loop:\n  {}",
        all.join("\n  ")
    );
}

/// The intended layering, bottom first: a module imports only modules of
/// earlier layers (or of its own layer, where the graph stays without a
/// loop). `exp` is the run loop shared by pretrain, finetune and eval;
/// `sweep` runs finetunes through it; the demo is an application of sweeps.
const LAYERS: &[&[&str]] = &[
    &["util"],
    &["sim"],
    &["device", "reference", "kernels"],
    &["model"],
    &["peft"],
    &["rl"],
    &["exp"],
    &["sweep"],
    &["demo"],
];
/// Beside the layers: the study's statistics and reports. They may import
/// the layers up to `BESIDE_ABOVE` (and each other); of the layers, only
/// `sweep` and later ones import them. `report` imports none of `exp`,
/// `sweep` and the demo.
const BESIDE: &[&str] = &["stats", "report"];
const BESIDE_ABOVE: &str = "rl";
const BESIDE_USED_FROM: &str = "sweep";

#[test]
fn modules_import_only_lower_layers() {
    let g = graphs(&root());
    let layer = |m: &str| LAYERS.iter().position(|l| l.contains(&m));
    let above = layer(BESIDE_ABOVE).unwrap();
    let used_from = layer(BESIDE_USED_FROM).unwrap();
    let mut bad = Vec::new();
    for (from, to) in &g.modules {
        for (t, at) in to {
            let ok = match (layer(from), layer(t)) {
                (Some(lf), Some(lt)) => lt <= lf,
                (Some(lf), None) => BESIDE.contains(&t.as_str()) && lf >= used_from,
                (None, Some(lt)) => BESIDE.contains(&from.as_str()) && lt <= above,
                (None, None) => BESIDE.contains(&from.as_str()) && BESIDE.contains(&t.as_str()),
            };
            if !ok {
                bad.push(format!("{from} -> {t}: {at}"));
            }
        }
        if layer(from).is_none() && !BESIDE.contains(&from.as_str()) {
            bad.push(format!(
                "{from}: a module that tests/module_graph.rs places nowhere"
            ));
        }
    }
    assert!(
        bad.is_empty(),
        "imports against the layering (tests/module_graph.rs, LAYERS):\n  {}",
        bad.join("\n  ")
    );
}

/// The scanner itself: comments and strings are not imports; nested groups,
/// `super::super` in test blocks and re-exports are.
#[test]
fn scanner_reads_paths_as_rust_does() {
    let t = tokenize(
        "// crate::a::x\n/* crate::b /* crate::c */ */ let s = \"crate::d\"; let r = r#\"crate::e\"#;\n\
         let c = '\"'; fn f<'a>(x: &'a str) {} use crate::g::{h::i, j::{k, l as m}, self};",
    );
    let f = SrcFile {
        rel: "src/z/y.rs".into(),
        base: vec!["z".into(), "y".into()],
        toks: t,
    };
    let got: Vec<String> = paths(&f, &BTreeSet::new())
        .iter()
        .map(|p| absolute(&p.scope, &p.segs).join("::"))
        .collect();
    assert_eq!(got, ["g::h::i", "g::j::k", "g::j::l", "g"]);
    let f = SrcFile {
        rel: "src/z/y.rs".into(),
        base: vec!["z".into(), "y".into()],
        toks: tokenize(
            "use super::{w, v::q}; #[cfg(test)] mod tests { use super::*; fn t() { super::super::u::f(); } }",
        ),
    };
    let got: Vec<String> = paths(&f, &BTreeSet::new())
        .iter()
        .map(|p| absolute(&p.scope, &p.segs).join("::"))
        .collect();
    assert_eq!(got, ["z::w", "z::v::q", "z::y", "z::u::f"]);
}

/// A loop through a `mod.rs` re-export, and one between modules through a
/// test block, are found in a made-up tree.
#[test]
fn loops_through_reexports_and_test_blocks_are_found() {
    let d = std::env::temp_dir().join(format!("morphadapt-module-graph-{}", std::process::id()));
    let files: &[(&str, &str)] = &[
        ("src/lib.rs", "pub mod m; pub mod n;"),
        ("src/m/mod.rs", "mod a; mod b; pub use b::Item;"),
        (
            "src/m/a.rs",
            "use super::Item; // crate::n::x in a comment\n",
        ),
        ("src/m/b.rs", "pub struct Item; fn f() { super::a::g(); }"),
        ("src/n/mod.rs", "pub mod c;"),
        (
            "src/n/c.rs",
            "#[cfg(test)] mod tests { use crate::m::{Item, self}; }",
        ),
        ("src/m/d.rs", "use crate::n::c;"),
    ];
    for (p, text) in files {
        let p = d.join(p);
        fs::create_dir_all(p.parent().unwrap()).unwrap();
        fs::write(p, text).unwrap();
    }
    let g = graphs(&d);
    fs::remove_dir_all(&d).ok();
    let files = cycles(&g.files["m"]);
    assert_eq!(files.len(), 1, "{files:?}");
    assert!(files[0].starts_with("a -> b -> a"), "{}", files[0]);
    let modules = cycles(&g.modules);
    assert_eq!(modules.len(), 1, "{modules:?}");
    assert!(modules[0].starts_with("m -> n -> m"), "{}", modules[0]);
}
