//! Architecture rules, checked by reading `src/**/*.rs` (the crate itself is not used):
//!
//! - no import cycle between the library's top-level modules (`flow`, `neural`, `sampler` and
//!   `metrics` form one layer, "samplers": the bank builder `sampler::build` sits above flow
//!   and neural, which use the sampler traits and metrics below it; [`PENDING_UPWARD`] lists
//!   imports being removed elsewhere);
//! - no import cycle between files; a `mod.rs` (or `lib.rs`) that re-exports or uses its own
//!   children is the module's facade, and those edges do not count;
//! - the library never refers to the command line (`cli` belongs to the binary).
//!
//! No module imports from a layer above it in the data-flow order ([`LAYERS`]).
//! `cargo test --test architecture -- --nocapture` (or `tools/module-deps.sh`) lists every edge.
//!
//! Paths are found by a small lexer: `use` trees and `crate::` / `super::` / `self::` /
//! `child_module::` paths in code, with `pub use` re-exports followed to the file that defines
//! the item. `#[cfg(test)]` modules are left out: tests may reach anywhere.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The data-flow order of the top-level modules, lowest first. A module may import from its own
/// layer and the layers below; an import from a higher layer is "upward". `report` and `plot`
/// format and draw what the lower layers produce, and `experiment` writes its tables and
/// figures with them, so they sit below `experiment`.
const LAYERS: &[&[&str]] = &[
    &["error", "progress", "simd", "largebuf"],
    &["dynamics"],
    &["grid"],
    &["config", "fileio", "trajectory"],
    &["levelset", "limits"],
    &["sampler", "metrics", "flow", "neural"],
    &["world", "cost"],
    &["control"],
    &["scenario"],
    &["sim"],
    &["report", "plot"],
    &["experiment"],
    &["prelude"],
    &["cli"],
];

/// Top-level modules checked as one node by the module-cycle rule.
const GROUPS: &[(&str, &[&str])] = &[("samplers", &["flow", "neural", "sampler", "metrics"])];

/// Upward module imports that are being removed elsewhere: left out of the module-cycle rule
/// until then (printed as pending; drop an entry once its imports are gone).
const PENDING_UPWARD: &[(&str, &str)] = &[];

/// File cycles that are known and owned elsewhere (listed so that a new one fails; remove an
/// entry once its cycle is gone). Each entry is the sorted set of files of one cycle.
const KNOWN_FILE_CYCLES: &[&[&str]] = &[
    // `ControllerConfig::build` makes each controller, each controller reads the config.
    &[
        "control/config.rs",
        "control/cu_log_mppi.rs",
        "control/cu_mppi.rs",
        "control/log_mppi.rs",
        "control/mppi.rs",
        "control/svg_mppi.rs",
    ],
];

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Tree {
    Lib,
    Bin,
}

/// An absolute path in one of the two crates.
#[derive(Debug, Clone, PartialEq, Eq)]
struct AbsPath {
    tree: Tree,
    segs: Vec<String>,
}

/// One module file.
#[derive(Debug)]
struct Module {
    tree: Tree,
    /// Module path from the crate root (`["flow", "graph"]`).
    path: Vec<String>,
    /// File, relative to `src/`.
    file: String,
    /// `mod.rs`, `lib.rs` or `main.rs`: the file may own child modules.
    owner: bool,
    children: BTreeMap<String, usize>,
    /// `pub use` re-exports: exported name -> what it names.
    reexports: BTreeMap<String, AbsPath>,
    /// Every path the file refers to.
    refs: Vec<AbsPath>,
}

// ---------------------------------------------------------------------------------------------
// Lexer: identifiers, `::` and single punctuation; comments and literals dropped.

fn lex(src: &str) -> Vec<String> {
    let c: Vec<char> = src.chars().collect();
    let n = c.len();
    let mut out = Vec::new();
    let mut i = 0;
    let at = |i: usize| if i < n { c[i] } else { '\0' };
    while i < n {
        let ch = c[i];
        if ch.is_whitespace() {
            i += 1;
        } else if ch == '/' && at(i + 1) == '/' {
            while i < n && c[i] != '\n' {
                i += 1;
            }
        } else if ch == '/' && at(i + 1) == '*' {
            let mut depth = 0;
            while i < n {
                if c[i] == '/' && at(i + 1) == '*' {
                    depth += 1;
                    i += 2;
                } else if c[i] == '*' && at(i + 1) == '/' {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
        } else if ch == '"' {
            i = skip_string(&c, i + 1);
            out.push("\"\"".into());
        } else if (ch == 'r' || ch == 'b') && raw_or_byte_string(&c, i).is_some() {
            i = raw_or_byte_string(&c, i).unwrap();
            out.push("\"\"".into());
        } else if ch == '\'' {
            if at(i + 1) == '\\' {
                i += 2;
                while i < n && c[i] != '\'' {
                    i += 1;
                }
                i += 1;
            } else if at(i + 2) == '\'' {
                i += 3;
            } else {
                // A lifetime or label.
                i += 1;
                while i < n && (c[i].is_alphanumeric() || c[i] == '_') {
                    i += 1;
                }
            }
        } else if ch.is_ascii_digit() {
            while i < n
                && (c[i].is_alphanumeric()
                    || c[i] == '_'
                    || (c[i] == '.' && at(i + 1).is_ascii_digit()))
            {
                i += 1;
            }
        } else if ch.is_alphabetic() || ch == '_' {
            if ch == 'r' && at(i + 1) == '#' {
                i += 2; // raw identifier
            }
            let start = i;
            while i < n && (c[i].is_alphanumeric() || c[i] == '_') {
                i += 1;
            }
            out.push(c[start..i].iter().collect());
        } else if ch == ':' && at(i + 1) == ':' {
            out.push("::".into());
            i += 2;
        } else {
            out.push(ch.to_string());
            i += 1;
        }
    }
    out
}

/// Past the closing quote of a string whose contents start at `i`.
fn skip_string(c: &[char], mut i: usize) -> usize {
    while i < c.len() {
        match c[i] {
            '\\' => i += 2,
            '"' => return i + 1,
            _ => i += 1,
        }
    }
    i
}

/// If a raw or byte string starts at `i` (`r"`, `r#"`, `b"`, `br"`, `br#"`), the index past it.
fn raw_or_byte_string(c: &[char], i: usize) -> Option<usize> {
    let mut j = i;
    if c.get(j) == Some(&'b') {
        j += 1;
        if c.get(j) == Some(&'"') {
            return Some(skip_string(c, j + 1));
        }
    }
    if c.get(j) != Some(&'r') {
        return None;
    }
    j += 1;
    let mut hashes = 0;
    while c.get(j) == Some(&'#') {
        hashes += 1;
        j += 1;
    }
    if c.get(j) != Some(&'"') {
        return None;
    }
    j += 1;
    while j < c.len() {
        if c[j] == '"' && (0..hashes).all(|h| c.get(j + 1 + h) == Some(&'#')) {
            return Some(j + 1 + hashes);
        }
        j += 1;
    }
    Some(j)
}

fn is_ident(t: &str) -> bool {
    t.chars()
        .next()
        .is_some_and(|c| c.is_alphabetic() || c == '_')
}

/// Whether the item whose first token (after any visibility) is `tokens[i]` carries a
/// `#[cfg(test)]`-like attribute.
fn is_test_item(tokens: &[String], mut i: usize) -> bool {
    // Skip back over `pub`, `pub(crate)`, `pub(super)`, `pub(in path)`.
    if i > 0 && tokens[i - 1] == ")" {
        let mut j = i - 1;
        while j > 0 && tokens[j] != "(" {
            j -= 1;
        }
        if j > 0 && tokens[j - 1] == "pub" {
            i = j - 1;
        }
    } else if i > 0 && tokens[i - 1] == "pub" {
        i -= 1;
    }
    // Attributes `# [ ... ]` right before.
    while i > 0 && tokens[i - 1] == "]" {
        let mut depth = 0;
        let mut j = i - 1;
        loop {
            match tokens[j].as_str() {
                "]" => depth += 1,
                "[" => {
                    depth -= 1;
                    if depth == 0 {
                        break;
                    }
                }
                _ => {}
            }
            if j == 0 {
                return false;
            }
            j -= 1;
        }
        if j == 0 || tokens[j - 1] != "#" {
            return false;
        }
        let attr = &tokens[j..i];
        if attr.iter().any(|t| t == "cfg") && attr.iter().any(|t| t == "test") {
            return true;
        }
        i = j - 1;
    }
    false
}

/// Index past the block that opens at `tokens[i] == "{"`.
fn skip_block(tokens: &[String], mut i: usize) -> usize {
    let mut depth = 0;
    while i < tokens.len() {
        match tokens[i].as_str() {
            "{" => depth += 1,
            "}" => {
                depth -= 1;
                if depth == 0 {
                    return i + 1;
                }
            }
            _ => {}
        }
        i += 1;
    }
    i
}

/// Parse a path or use tree starting at `tokens[i]`; push every leaf path (with its alias)
/// into `out`. Returns the index past the tree.
fn use_tree(
    tokens: &[String],
    mut i: usize,
    mut prefix: Vec<String>,
    out: &mut Vec<(Vec<String>, String)>,
) -> usize {
    loop {
        let t = tokens.get(i).map(String::as_str).unwrap_or(";");
        if t == "{" {
            i += 1;
            loop {
                match tokens.get(i).map(String::as_str) {
                    None => return i,
                    Some("}") => return i + 1,
                    Some(",") => i += 1,
                    Some(_) => i = use_tree(tokens, i, prefix.clone(), out),
                }
            }
        } else if t == "*" {
            prefix.push("*".into());
            out.push((prefix, "*".into()));
            return i + 1;
        } else if is_ident(t) && t != "as" {
            prefix.push(t.to_string());
            i += 1;
            if tokens.get(i).map(String::as_str) == Some("::") {
                i += 1;
                continue;
            }
            let mut alias = t.to_string();
            if tokens.get(i).map(String::as_str) == Some("as") {
                alias = tokens.get(i + 1).cloned().unwrap_or_default();
                i += 2;
            }
            if alias == "self" {
                alias = prefix
                    .get(prefix.len().wrapping_sub(2))
                    .cloned()
                    .unwrap_or_default();
            }
            out.push((prefix, alias));
            return i;
        } else {
            if !prefix.is_empty() {
                let alias = prefix.last().cloned().unwrap_or_default();
                out.push((prefix, alias));
            }
            return i;
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The module trees.

struct Crate {
    src: PathBuf,
    modules: Vec<Module>,
    roots: BTreeMap<Tree, usize>,
}

impl Crate {
    fn load(src: &Path) -> Self {
        let mut c = Crate {
            src: src.to_path_buf(),
            modules: Vec::new(),
            roots: BTreeMap::new(),
        };
        for (tree, file) in [(Tree::Lib, "lib.rs"), (Tree::Bin, "main.rs")] {
            if src.join(file).exists() {
                let root = c.add(tree, Vec::new(), file.to_string(), true);
                c.roots.insert(tree, root);
            }
        }
        c
    }

    /// Read one module file (and, recursively, its child files).
    fn add(&mut self, tree: Tree, path: Vec<String>, file: String, owner: bool) -> usize {
        let text =
            std::fs::read_to_string(self.src.join(&file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        let tokens = lex(&text);
        let idx = self.modules.len();
        self.modules.push(Module {
            tree,
            path: path.clone(),
            file: file.clone(),
            owner,
            children: BTreeMap::new(),
            reexports: BTreeMap::new(),
            refs: Vec::new(),
        });
        // Child files: `mod name;` outside test code.
        let dir = if owner {
            Path::new(&file).parent().unwrap().to_path_buf()
        } else {
            Path::new(&file).with_extension("")
        };
        let mut i = 0;
        while i < tokens.len() {
            if tokens[i] == "mod" && i + 2 < tokens.len() && is_ident(&tokens[i + 1]) {
                let test = is_test_item(&tokens, i);
                if tokens[i + 2] == "{" && test {
                    i = skip_block(&tokens, i + 2);
                    continue;
                }
                if tokens[i + 2] == ";" && !test {
                    let name = tokens[i + 1].clone();
                    let flat = dir.join(format!("{name}.rs"));
                    let nested = dir.join(&name).join("mod.rs");
                    let (child_file, child_owner) = if self.src.join(&flat).exists() {
                        (flat, false)
                    } else {
                        (nested, true)
                    };
                    let mut child_path = path.clone();
                    child_path.push(name.clone());
                    let child_file = child_file.to_string_lossy().replace('\\', "/");
                    let ci = self.add(tree, child_path, child_file, child_owner);
                    self.modules[idx].children.insert(name, ci);
                }
            }
            i += 1;
        }
        self.scan(idx, &tokens);
        idx
    }

    /// Collect the paths and re-exports of module `idx`.
    fn scan(&mut self, idx: usize, tokens: &[String]) {
        let tree = self.modules[idx].tree;
        let children: BTreeSet<String> = self.modules[idx].children.keys().cloned().collect();
        let base = self.modules[idx].path.clone();
        // Inline (non-test) modules: (name, brace depth at which they close).
        let mut inline: Vec<(String, usize)> = Vec::new();
        let mut depth = 0usize;
        let mut refs = Vec::new();
        let mut reexports = BTreeMap::new();
        let mut i = 0;
        while i < tokens.len() {
            let t = tokens[i].as_str();
            match t {
                "{" => {
                    depth += 1;
                    i += 1;
                    continue;
                }
                "}" => {
                    depth = depth.saturating_sub(1);
                    if inline.last().is_some_and(|(_, d)| *d == depth) {
                        inline.pop();
                    }
                    i += 1;
                    continue;
                }
                _ => {}
            }
            if t == "mod" && i + 2 < tokens.len() && tokens[i + 2] == "{" {
                if is_test_item(tokens, i) {
                    i = skip_block(tokens, i + 2);
                } else {
                    inline.push((tokens[i + 1].clone(), depth));
                    depth += 1;
                    i += 3;
                }
                continue;
            }
            let mut here = base.clone();
            here.extend(inline.iter().map(|(n, _)| n.clone()));
            let here_children = if inline.is_empty() {
                children.clone()
            } else {
                BTreeSet::new()
            };
            let after_sep = i > 0 && (tokens[i - 1] == "::" || tokens[i - 1] == ".");
            if t == "use" {
                let public = i > 0 && (tokens[i - 1] == "pub" || tokens[i - 1] == ")");
                let mut leaves = Vec::new();
                let end = use_tree(tokens, i + 1, Vec::new(), &mut leaves);
                for (segs, alias) in leaves {
                    if let Some(p) = absolute(tree, &here, &here_children, &segs) {
                        if public && inline.is_empty() && alias != "*" {
                            reexports.insert(alias, p.clone());
                        }
                        refs.push(p);
                    }
                }
                i = end;
                continue;
            }
            let starts_path = tokens.get(i + 1).map(String::as_str) == Some("::")
                && !after_sep
                && (matches!(t, "crate" | "super" | "self")
                    || (t == "cuniform" && tree == Tree::Bin)
                    || here_children.contains(t));
            if starts_path {
                let mut leaves = Vec::new();
                let end = use_tree(tokens, i, Vec::new(), &mut leaves);
                for (segs, _) in leaves {
                    if let Some(p) = absolute(tree, &here, &here_children, &segs) {
                        refs.push(p);
                    }
                }
                i = end.max(i + 1);
                continue;
            }
            i += 1;
        }
        self.modules[idx].refs = refs;
        self.modules[idx].reexports = reexports;
    }

    /// The module file that `p` names (following re-exports); `None` outside the crates.
    fn resolve(&self, p: &AbsPath, hops: usize) -> Option<usize> {
        let mut m = *self.roots.get(&p.tree)?;
        let mut i = 0;
        while i < p.segs.len() {
            match self.modules[m].children.get(&p.segs[i]) {
                Some(&c) => {
                    m = c;
                    i += 1;
                }
                None => break,
            }
        }
        if i < p.segs.len() && hops < 16 {
            if let Some(target) = self.modules[m].reexports.get(&p.segs[i]) {
                let mut next = target.clone();
                next.segs.extend(p.segs[i + 1..].iter().cloned());
                if next != *p {
                    if let Some(t) = self.resolve(&next, hops + 1) {
                        return Some(t);
                    }
                }
            }
        }
        Some(m)
    }

    /// Top-level module name of a file (`cli` for the whole binary, `lib` for `lib.rs`).
    fn top(&self, m: usize) -> String {
        let md = &self.modules[m];
        match md.tree {
            Tree::Bin => "cli".into(),
            Tree::Lib => md.path.first().cloned().unwrap_or_else(|| "lib".into()),
        }
    }

    fn is_root(&self, m: usize) -> bool {
        self.modules[m].path.is_empty()
    }

    /// File edges `(from, to, facade)`; `facade` marks an owner file using its own descendant.
    fn edges(&self) -> BTreeSet<(usize, usize, bool)> {
        let mut out = BTreeSet::new();
        for (m, md) in self.modules.iter().enumerate() {
            for r in &md.refs {
                let Some(t) = self.resolve(r, 0) else {
                    continue;
                };
                if t == m || self.is_root(t) {
                    continue;
                }
                let to = &self.modules[t];
                let facade = md.owner
                    && to.tree == md.tree
                    && to.path.len() > md.path.len()
                    && to.path.starts_with(&md.path);
                out.insert((m, t, facade));
            }
        }
        out
    }
}

/// `segs` (a path as written in module `here`) as an absolute path, or `None` for paths into
/// other crates.
fn absolute(
    tree: Tree,
    here: &[String],
    children: &BTreeSet<String>,
    segs: &[String],
) -> Option<AbsPath> {
    let first = segs.first()?;
    let (tree, mut path, rest) = match first.as_str() {
        "crate" => (tree, Vec::new(), &segs[1..]),
        "cuniform" if tree == Tree::Bin => (Tree::Lib, Vec::new(), &segs[1..]),
        "self" => (tree, here.to_vec(), &segs[1..]),
        "super" => {
            let mut p = here.to_vec();
            let mut k = 0;
            while segs.get(k).map(String::as_str) == Some("super") {
                p.pop();
                k += 1;
            }
            (tree, p, &segs[k..])
        }
        name if children.contains(name) => (tree, here.to_vec(), segs),
        _ => return None,
    };
    for s in rest {
        if s != "self" && s != "*" {
            path.push(s.clone());
        }
    }
    Some(AbsPath { tree, segs: path })
}

/// Strongly connected components with more than one node (Tarjan).
fn cycles<N: Ord + Clone>(nodes: &[N], edges: &BTreeSet<(N, N)>) -> Vec<Vec<N>> {
    let index_of: BTreeMap<&N, usize> = nodes.iter().enumerate().map(|(i, n)| (n, i)).collect();
    let mut adj = vec![Vec::new(); nodes.len()];
    for (a, b) in edges {
        adj[index_of[a]].push(index_of[b]);
    }
    struct St {
        index: Vec<Option<usize>>,
        low: Vec<usize>,
        on: Vec<bool>,
        stack: Vec<usize>,
        next: usize,
        out: Vec<Vec<usize>>,
    }
    fn visit(v: usize, adj: &[Vec<usize>], s: &mut St) {
        s.index[v] = Some(s.next);
        s.low[v] = s.next;
        s.next += 1;
        s.stack.push(v);
        s.on[v] = true;
        for &w in &adj[v] {
            match s.index[w] {
                None => {
                    visit(w, adj, s);
                    s.low[v] = s.low[v].min(s.low[w]);
                }
                Some(iw) if s.on[w] => s.low[v] = s.low[v].min(iw),
                _ => {}
            }
        }
        if Some(s.low[v]) == s.index[v] {
            let mut comp = Vec::new();
            loop {
                let w = s.stack.pop().unwrap();
                s.on[w] = false;
                comp.push(w);
                if w == v {
                    break;
                }
            }
            if comp.len() > 1 {
                s.out.push(comp);
            }
        }
    }
    let n = nodes.len();
    let mut s = St {
        index: vec![None; n],
        low: vec![0; n],
        on: vec![false; n],
        stack: Vec::new(),
        next: 0,
        out: Vec::new(),
    };
    for v in 0..n {
        if s.index[v].is_none() {
            visit(v, &adj, &mut s);
        }
    }
    s.out
        .into_iter()
        .map(|c| {
            let mut c: Vec<N> = c.into_iter().map(|i| nodes[i].clone()).collect();
            c.sort();
            c
        })
        .collect()
}

fn layer(module: &str) -> Option<usize> {
    LAYERS.iter().position(|l| l.contains(&module))
}

fn group(module: &str) -> String {
    GROUPS
        .iter()
        .find(|(_, members)| members.contains(&module))
        .map_or_else(|| module.to_string(), |(g, _)| g.to_string())
}

fn load() -> Crate {
    Crate::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"))
}

#[test]
fn no_import_cycles() {
    let c = load();
    let edges = c.edges();
    let name = |m: usize| {
        let md = &c.modules[m];
        match md.tree {
            Tree::Lib => md.file.clone(),
            Tree::Bin => format!("bin:{}", md.file),
        }
    };

    // Top-level modules.
    let mut top_edges: BTreeMap<(String, String), usize> = BTreeMap::new();
    for &(a, b, _) in edges.iter().filter(|e| !c.is_root(e.0)) {
        let (ta, tb) = (c.top(a), c.top(b));
        if ta != tb {
            *top_edges.entry((ta, tb)).or_default() += 1;
        }
    }
    println!("# top-level module imports (count of file edges)");
    for ((a, b), n) in &top_edges {
        println!("{a} -> {b} ({n})");
    }
    let tops: BTreeSet<String> = top_edges
        .keys()
        .flat_map(|(a, b)| [a.clone(), b.clone()])
        .collect();
    let raw: BTreeSet<(String, String)> = top_edges.keys().cloned().collect();
    let tops_v: Vec<String> = tops.iter().cloned().collect();
    for cyc in cycles(&tops_v, &raw) {
        println!("note: module cycle before grouping layers and pending imports: {cyc:?}");
    }
    println!("\n# imports against the data-flow order");
    let mut upward = Vec::new();
    for (a, b) in &raw {
        match (layer(a), layer(b)) {
            (Some(la), Some(lb)) if la < lb => {
                println!("upward: {a} -> {b}");
                if !PENDING_UPWARD.contains(&(a.as_str(), b.as_str())) {
                    upward.push(format!("{a} -> {b}"));
                }
            }
            (None, _) | (_, None) => println!("unranked: {a} -> {b} (add it to LAYERS)"),
            _ => {}
        }
    }
    assert!(
        upward.is_empty(),
        "modules importing from a layer above them in the data flow: {upward:?}"
    );
    for &(a, b) in PENDING_UPWARD {
        if raw.contains(&(a.to_string(), b.to_string())) {
            println!("pending (not in the cycle rule yet): {a} -> {b}");
        } else {
            println!("note: {a} -> {b} is gone: remove it from PENDING_UPWARD");
        }
    }
    let grouped: BTreeSet<(String, String)> = raw
        .iter()
        .filter(|(a, b)| !PENDING_UPWARD.contains(&(a.as_str(), b.as_str())))
        .map(|(a, b)| (group(a), group(b)))
        .filter(|(a, b)| a != b)
        .collect();
    let gnodes: Vec<String> = grouped
        .iter()
        .flat_map(|(a, b)| [a.clone(), b.clone()])
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    let module_cycles = cycles(&gnodes, &grouped);

    // Files.
    println!("\n# file imports (facade: an owner file using its own child)");
    for &(a, b, facade) in &edges {
        let tag = if facade { " (facade)" } else { "" };
        println!("{} -> {}{tag}", name(a), name(b));
    }
    let files: Vec<usize> = (0..c.modules.len()).collect();
    let all: BTreeSet<(usize, usize)> = edges.iter().map(|&(a, b, _)| (a, b)).collect();
    let real: BTreeSet<(usize, usize)> = edges
        .iter()
        .filter(|e| !e.2)
        .map(|&(a, b, _)| (a, b))
        .collect();
    let real_cycles = cycles(&files, &real);
    for cyc in cycles(&files, &all) {
        if !real_cycles.contains(&cyc) {
            let names: Vec<String> = cyc.iter().map(|&m| name(m)).collect();
            println!("note: cycle through a facade (allowed): {names:?}");
        }
    }
    let mut file_cycles = Vec::new();
    for cyc in real_cycles {
        let mut names: Vec<String> = cyc.iter().map(|&m| name(m)).collect();
        names.sort();
        let known = KNOWN_FILE_CYCLES
            .iter()
            .any(|k| k.iter().map(|s| s.to_string()).collect::<Vec<_>>() == names);
        if known {
            println!("known file cycle (owned elsewhere): {names:?}");
        } else {
            file_cycles.push(names);
        }
    }
    assert!(
        module_cycles.is_empty() && file_cycles.is_empty(),
        "import cycles between top-level modules: {module_cycles:?}; between files: \
         {file_cycles:?}"
    );
}

#[test]
fn the_library_does_not_know_the_command_line() {
    let c = load();
    for md in c.modules.iter().filter(|m| m.tree == Tree::Lib) {
        assert_ne!(
            md.path.first().map(String::as_str),
            Some("cli"),
            "{}",
            md.file
        );
        for r in &md.refs {
            assert_ne!(
                r.segs.first().map(String::as_str),
                Some("cli"),
                "{} refers to {:?}",
                md.file,
                r.segs
            );
        }
    }
}

#[test]
fn the_lexer_and_the_use_trees() {
    let t = lex("use crate::{a::{self, B}, c::*}; // crate::x\n let s = \"crate::y\"; 'q'; 'a");
    let i = t.iter().position(|x| x == "crate").unwrap();
    let mut out = Vec::new();
    use_tree(&t, i, Vec::new(), &mut out);
    let paths: Vec<String> = out.iter().map(|(p, _)| p.join("::")).collect();
    assert_eq!(paths, ["crate::a::self", "crate::a::B", "crate::c::*"]);
    assert_eq!(out[0].1, "a");
    assert!(!t.iter().any(|x| x == "x" || x == "y" || x == "q"));
    let test_mod = lex("#[cfg(test)]\nmod tests { use crate::z; }");
    let m = test_mod.iter().position(|x| x == "mod").unwrap();
    assert!(is_test_item(&test_mod, m));
    let nodes = [1, 2, 3, 4];
    let e: BTreeSet<(i32, i32)> = [(1, 2), (2, 3), (3, 1), (3, 4)].into_iter().collect();
    assert_eq!(cycles(&nodes, &e), vec![vec![1, 2, 3]]);
}
