//! The docs cannot go stale unnoticed: every command they show is checked against the real CLI,
//! the cheap ones are run, every relative link is checked against the files, and the CLI
//! reference against the CLI's own flags.
//!
//! Commands are found in fenced code blocks (line by line, `\` continuations joined) and in
//! inline code spans (which may run over a line break) of README.md, BENCHMARKS.md and
//! docs/*.md, wherever a segment starts (after `VAR=value` prefixes and a `/usr/bin/time`
//! wrapper) with `gridtrace`, `target/release/gridtrace`, `cargo run`, `cargo test` or
//! `cargo bench`. Each `gridtrace` command:
//! - uses only a subcommand and flags that its `--help` lists;
//! - unless it elides something (`...`, `..`, `[options]`), is parsed for real: the binary runs
//!   with the same arguments under `GRIDTRACE_PARSE_ONLY`, which stops it once clap has
//!   accepted them (values, conflicts and required arguments included). `a|b` in a token stands
//!   for alternatives, each of which is parsed;
//! - names only input files that exist: `scenes/...`, `benches/...` always, `../shared/models/...`
//!   only where `../shared/models` exists beside the checkout (a clone without it passes).
//!
//! **Run, not only parsed:** every `gridtrace` (or `cargo run --release -- ...`) command in a
//! shell block (info string `sh`, `bash`, `shell` or `console`) runs as written, environment
//! prefixes included (a timing wrapper is left out), each alternative of `a|b` once, and must
//! succeed and write every output it names (`-o`, `--aov`, `--out`, `--plots`, `--diff`). A
//! document's commands run in order in one scratch directory of its own, where `scenes/` and
//! `benches/` are the checkout's and `../shared` is the one beside the checkout, so outputs are
//! relative paths there. A command that names `../shared/models` runs only where that exists; a
//! `--gpu` command without an adapter is reported and passes, except under `CI=true`. A command
//! already run for an earlier document is not run again: its outputs are copied. Measurements
//! (full-size renders, sweeps of minutes, placeholders such as `MODEL`) go in a block whose info
//! string is `sh measured`: those are parsed only, as are inline spans. `cargo test` commands are
//! what `.ci/run` runs (checked for the README's below).
//!
//! `cargo run --example NAME`, `cargo test --test NAME`, `cargo bench --bench NAME` and
//! `--features F` must name an example, test, bench or feature that exists.

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

/// The Markdown files whose commands are checked.
fn command_docs() -> Vec<PathBuf> {
    let mut files = vec![root().join("README.md"), root().join("BENCHMARKS.md")];
    files.extend(markdown_in(&root().join("docs")));
    files
}

/// Every Markdown file whose links are checked.
fn linked_docs() -> Vec<PathBuf> {
    let mut files = command_docs();
    for extra in ["ARCHITECTURE.md", "scenes/README.md"] {
        let p = root().join(extra);
        if p.exists() {
            files.push(p);
        }
    }
    files
}

fn markdown_in(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> =
        std::fs::read_dir(dir).map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect()).unwrap_or_default();
    files.retain(|p| p.extension().is_some_and(|e| e == "md"));
    files.sort();
    files
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

// ---------------------------------------------------------------------------------------------
// Extraction

/// A command found in a document: its 1-based line, its text and whether the test runs it.
#[derive(Debug, Clone, PartialEq)]
struct Found {
    line: usize,
    text: String,
    /// A line of a shell block not marked `measured`.
    run: bool,
}

/// Whether the lines of a fenced block with this info string are run: a shell block's are,
/// unless it is marked `measured`.
fn runs_block(info: &str) -> bool {
    let mut words = info.split_whitespace();
    let shell = words.next().is_some_and(|lang| matches!(lang, "sh" | "bash" | "shell" | "console"));
    shell && !words.any(|w| w == "measured")
}

/// The command-like snippets of a Markdown text: lines of fenced blocks and inline code spans.
fn snippets(markdown: &str) -> Vec<Found> {
    let mut out = Vec::new();
    let mut in_fence = false;
    let mut run = false;
    let mut pending: Option<Found> = None;
    // Prose lines (outside fences) are joined per paragraph so a span may cross a line break.
    let mut para = String::new();
    let mut para_start = 0;
    let flush_para = |para: &mut String, start: usize, out: &mut Vec<Found>| {
        out.extend(inline_spans(para, start));
        para.clear();
    };
    for (i, line) in markdown.lines().enumerate() {
        let n = i + 1;
        if let Some(info) = line.trim_start().strip_prefix("```") {
            flush_para(&mut para, para_start, &mut out);
            in_fence = !in_fence;
            run = in_fence && runs_block(info);
            continue;
        }
        if in_fence {
            let text = line.trim();
            let text = text.strip_prefix("$ ").unwrap_or(text);
            let joined = match pending.take() {
                Some(p) => Found { line: p.line, text: format!("{} {}", p.text, text), run },
                None => Found { line: n, text: text.to_string(), run },
            };
            if let Some(stripped) = joined.text.strip_suffix('\\') {
                pending = Some(Found { line: joined.line, text: stripped.trim_end().to_string(), run });
            } else {
                out.push(joined);
            }
        } else if line.trim().is_empty() {
            flush_para(&mut para, para_start, &mut out);
        } else {
            if para.is_empty() {
                para_start = n;
            }
            para.push_str(line);
            para.push('\n');
        }
    }
    flush_para(&mut para, para_start, &mut out);
    out
}

/// Inline code spans (single backticks) of a paragraph starting at line `start`.
fn inline_spans(para: &str, start: usize) -> Vec<Found> {
    let mut out = Vec::new();
    let mut rest = para;
    let mut line = start;
    while let Some(open) = rest.find('`') {
        line += rest[..open].matches('\n').count();
        let after = &rest[open + 1..];
        let Some(close) = after.find('`') else { break };
        let span = &after[..close];
        // Table cells escape the pipe.
        let text = span.replace("\\|", "|").replace('\n', " ");
        out.push(Found { line, text: text.trim().to_string(), run: false });
        line += span.matches('\n').count();
        rest = &after[close + 1..];
    }
    out
}

/// Shell-like words: whitespace-separated, with '...' and "..." quoting.
fn words(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut quote: Option<char> = None;
    let mut has = false;
    for c in text.chars() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => cur.push(c),
            None if c == '"' || c == '\'' => {
                quote = Some(c);
                has = true;
            }
            None if c.is_whitespace() => {
                if has || !cur.is_empty() {
                    out.push(std::mem::take(&mut cur));
                }
                has = false;
            }
            None => cur.push(c),
        }
    }
    if has || !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// What a command runs.
#[derive(Debug, Clone, PartialEq)]
enum Invocation {
    /// The gridtrace binary with these arguments (after its name).
    Gridtrace(Vec<String>),
    /// `cargo run/test/bench` with cargo's own options; only what they name is checked.
    Cargo(Vec<String>),
    /// `cargo run [options] -- ARGS`: cargo's options, then the binary's arguments.
    CargoRun(Vec<String>, Vec<String>),
}

/// Environment assignments (`NAME=value`) a command starts with.
type Env = Vec<(String, String)>;

/// The invocations in one snippet (segments split at `&&`, `||` and `;`), or none when it does
/// not start like a command.
fn invocations(snippet: &str) -> Vec<Invocation> {
    commands(snippet).into_iter().map(|(_, inv)| inv).collect()
}

/// The invocations in one snippet with the environment each is given.
fn commands(snippet: &str) -> Vec<(Env, Invocation)> {
    let mut out = Vec::new();
    let mut segment = Vec::new();
    for w in words(snippet).into_iter().chain([";".to_string()]) {
        if w == "&&" || w == "||" || w == ";" {
            if let Some(command) = invocation(&segment) {
                out.push(command);
            }
            segment.clear();
        } else {
            segment.push(w);
        }
    }
    out
}

fn invocation(words: &[String]) -> Option<(Env, Invocation)> {
    let mut w = words;
    let mut env = Env::new();
    while let Some((name, value)) = w.first().filter(|x| is_env_assignment(x)).and_then(|x| x.split_once('=')) {
        env.push((name.to_string(), value.to_string()));
        w = &w[1..];
    }
    // A timing wrapper.
    if w.first().is_some_and(|x| x == "/usr/bin/time" || x == "time") {
        w = &w[1..];
        while let Some(x) = w.first() {
            if x == "-f" || x == "-o" {
                w = w.get(2..)?;
            } else if x.starts_with('-') {
                w = &w[1..];
            } else {
                break;
            }
        }
    }
    let first = w.first()?;
    if first == "gridtrace" || first.ends_with("target/release/gridtrace") {
        return Some((env, Invocation::Gridtrace(w[1..].to_vec())));
    }
    if first == "cargo" && w.get(1).is_some_and(|c| c == "run" || c == "test" || c == "bench") {
        let sub = &w[1..];
        if sub[0] == "run" && !sub.iter().any(|x| x == "--example" || x == "--bin") {
            let sep = sub.iter().position(|x| x == "--")?;
            return Some((env, Invocation::CargoRun(sub[..sep].to_vec(), sub[sep + 1..].to_vec())));
        }
        return Some((env, Invocation::Cargo(sub.to_vec())));
    }
    None
}

fn is_env_assignment(w: &str) -> bool {
    match w.split_once('=') {
        Some((name, _)) => {
            !name.is_empty()
                && name.chars().all(|c| c.is_ascii_uppercase() || c.is_ascii_digit() || c == '_')
                && !name.starts_with(|c: char| c.is_ascii_digit())
        }
        None => false,
    }
}

// ---------------------------------------------------------------------------------------------
// Checking

/// `--help` of a subcommand (or of the top level for ""), cached.
fn help(sub: &str) -> Option<String> {
    static CACHE: Mutex<Option<HashMap<String, Option<String>>>> = Mutex::new(None);
    let mut guard = CACHE.lock().unwrap();
    let cache = guard.get_or_insert_with(HashMap::new);
    cache
        .entry(sub.to_string())
        .or_insert_with(|| {
            let mut cmd = Command::new(env!("CARGO_BIN_EXE_gridtrace"));
            if !sub.is_empty() {
                cmd.arg(sub);
            }
            let out = cmd.arg("--help").output().expect("run gridtrace --help");
            out.status.success().then(|| String::from_utf8_lossy(&out.stdout).into_owned())
        })
        .clone()
}

/// The flags (`--long` and `-s`) a `--help` text lists.
fn flags_in_help(help: &str) -> BTreeSet<String> {
    let mut flags = BTreeSet::new();
    for line in help.lines() {
        let line = line.trim_start();
        if !line.starts_with('-') {
            continue;
        }
        for tok in line.split([' ', ',']) {
            if tok.is_empty() {
                continue;
            }
            if !tok.starts_with('-') {
                if tok.starts_with('<') || tok.starts_with('[') {
                    continue;
                }
                break;
            }
            flags.insert(tok.split(['=', '[', '<']).next().unwrap().to_string());
        }
    }
    flags
}

/// The subcommands the top-level `--help` lists.
fn subcommands() -> BTreeSet<String> {
    let top = help("").expect("gridtrace --help");
    let mut subs = BTreeSet::new();
    let mut in_commands = false;
    for line in top.lines() {
        if line.starts_with("Commands:") {
            in_commands = true;
        } else if in_commands {
            match line.split_whitespace().next() {
                Some(name) if line.starts_with("  ") => {
                    subs.insert(name.to_string());
                }
                _ => in_commands = false,
            }
        }
    }
    subs
}

fn is_flag(w: &str) -> bool {
    w.starts_with('-') && w.len() > 1 && w != "--" && !w[1..].starts_with(|c: char| c.is_ascii_digit() || c == '.')
}

/// Alternatives `a|b|c` of the arguments, one variant per alternative index.
fn variants(args: &[String]) -> Vec<Vec<String>> {
    let n = args.iter().map(|a| a.split('|').count()).max().unwrap_or(1);
    (0..n)
        .map(|k| {
            args.iter()
                .map(|a| {
                    let alts: Vec<&str> = a.split('|').collect();
                    alts[k.min(alts.len() - 1)].to_string()
                })
                .collect()
        })
        .collect()
}

/// A command's own words (a pipe or a redirection ends it), and whether it elides something
/// (`...`, `..`, `[options]`), in which case the brackets and elisions are dropped.
fn command_words(args: &[String]) -> (Vec<String>, bool) {
    let end = args.iter().position(|a| a == "|" || a.starts_with('>') || a.starts_with("2>")).unwrap_or(args.len());
    let elided = args.iter().any(|a| a == "..." || a == ".." || a.starts_with('['));
    let words = if elided {
        args.iter()
            .map(|a| a.trim_matches(|c| c == '[' || c == ']').to_string())
            .filter(|a| !a.is_empty() && a != "|" && a != "..." && a != "..")
            .collect()
    } else {
        args[..end].to_vec()
    };
    (words, elided)
}

/// Checks one gridtrace command; the error says what is wrong.
fn check_gridtrace(args: &[String]) -> Result<(), String> {
    let (args, elided) = command_words(args);
    // The program named alone (`gridtrace`, `target/release/gridtrace`) is a mention.
    let Some(sub) = args.first() else { return Ok(()) };
    // `gridtrace --version`: a top-level flag.
    if is_flag(sub) {
        let top = flags_in_help(&help("").expect("gridtrace --help"));
        return match args.iter().find(|a| !top.contains(a.as_str())) {
            None => Ok(()),
            Some(a) => Err(format!("`gridtrace` has no top-level `{a}`")),
        };
    }
    if !subcommands().contains(sub) {
        return Err(format!("`{sub}` is not a subcommand ({:?})", subcommands()));
    }
    let known = flags_in_help(&help(sub).ok_or_else(|| format!("`gridtrace {sub} --help` failed"))?);
    for a in &args[1..] {
        for alt in a.split('|') {
            if is_flag(alt) {
                let name = alt.split('=').next().unwrap();
                if !known.contains(name) {
                    return Err(format!("`gridtrace {sub}` has no flag `{name}`"));
                }
            }
        }
    }
    // A bare mention of a subcommand (`gridtrace compare`) names it and no more.
    if elided || args.len() == 1 {
        return Ok(());
    }
    for variant in variants(&args) {
        check_inputs(&variant)?;
        let out = Command::new(env!("CARGO_BIN_EXE_gridtrace"))
            .args(&variant)
            .env("GRIDTRACE_PARSE_ONLY", "1")
            .current_dir(root())
            .output()
            .expect("run gridtrace");
        if !out.status.success() {
            return Err(format!(
                "`gridtrace {}` does not parse: {}",
                variant.join(" "),
                String::from_utf8_lossy(&out.stderr).trim()
            ));
        }
    }
    Ok(())
}

/// The input files a command names must exist (shared models only where they are present).
fn check_inputs(args: &[String]) -> Result<(), String> {
    let positional_inputs = match args[0].as_str() {
        "render" | "bench" | "plot" => 1,
        _ => 0,
    };
    let mut positionals = Vec::new();
    let mut i = 1;
    while i < args.len() {
        let a = &args[i];
        if is_flag(a) {
            // Every value-taking flag of these subcommands takes exactly one word; the switches
            // take none.
            let switch = matches!(
                a.as_str(),
                "--cpu"
                    | "--gpu"
                    | "--reference"
                    | "-v"
                    | "--verbose"
                    | "--stats"
                    | "-q"
                    | "--quiet"
                    | "--confine-reads"
                    | "--json"
                    | "--light-buffer"
            );
            let takes_optional = a == "--light-buffer";
            i += 1;
            if !switch || (takes_optional && args.get(i).is_some_and(|v| !is_flag(v))) {
                i += 1;
            }
        } else {
            positionals.push(a.clone());
            i += 1;
        }
    }
    for p in positionals.iter().take(positional_inputs) {
        let shared = root().join("../shared/models").is_dir();
        let must_exist =
            p.starts_with("scenes/") || p.starts_with("benches/") || (p.starts_with("../shared/models/") && shared);
        if must_exist && !root().join(p).exists() {
            return Err(format!("input `{p}` does not exist"));
        }
    }
    Ok(())
}

/// Checks what a cargo command names: examples, tests, benches, features (of the renderer's
/// package at the root or the command line's in `cli/`).
fn check_cargo(args: &[String]) -> Result<(), String> {
    let manifest = read(&root().join("Cargo.toml")) + &read(&root().join("cli/Cargo.toml"));
    let in_either = |kind: &str, name: &str| {
        root().join(format!("{kind}/{name}.rs")).exists() || root().join(format!("cli/{kind}/{name}.rs")).exists()
    };
    let mut i = 0;
    while i < args.len() {
        let a = args[i].as_str();
        let value = args.get(i + 1).map(String::as_str).unwrap_or("");
        match a {
            "--" => break,
            "--example" if !in_either("examples", value) => {
                return Err(format!("no example `{value}`"));
            }
            "--test" if !in_either("tests", value) => {
                return Err(format!("no test `{value}`"));
            }
            "--bench" if !manifest.contains(&format!("name = \"{value}\"")) => {
                return Err(format!("no bench `{value}`"));
            }
            "--features" => {
                for f in value.split(',') {
                    if !manifest.contains(&format!("\n{f} = [")) {
                        return Err(format!("no feature `{f}`"));
                    }
                }
            }
            _ => {}
        }
        i += 1;
    }
    Ok(())
}

fn check_invocation(inv: &Invocation) -> Result<(), String> {
    match inv {
        Invocation::Gridtrace(args) => check_gridtrace(args),
        Invocation::Cargo(args) => check_cargo(args),
        Invocation::CargoRun(cargo, args) => check_cargo(cargo).and_then(|()| check_gridtrace(args)),
    }
}

/// Checks every command of a Markdown text; returns how many it checked and the failures.
fn check_markdown(markdown: &str) -> (usize, Vec<String>) {
    let mut count = 0;
    let mut failures = Vec::new();
    for found in snippets(markdown) {
        for inv in invocations(&found.text) {
            count += 1;
            if let Err(e) = check_invocation(&inv) {
                failures.push(format!("line {}: `{}`: {e}", found.line, found.text));
            }
        }
    }
    (count, failures)
}

// ---------------------------------------------------------------------------------------------
// Running

/// What running the commands of the shell blocks came to.
#[derive(Default)]
struct Runs {
    /// Commands run (each alternative counted).
    ran: usize,
    /// Commands whose outputs were copied from an earlier document's identical command.
    reused: usize,
    /// Commands not run here, and why (no GPU adapter, no shared models).
    skipped: Vec<String>,
    /// The outputs of each command run so far, by environment and arguments, in the scratch
    /// directory of the document that ran it.
    done: HashMap<(Env, Vec<String>), (PathBuf, Vec<String>)>,
}

/// A document's scratch directory: the working directory of its commands, with the checkout's
/// `scenes/` and `benches/` in it and `../shared` beside it where the checkout has one.
struct Scratch {
    _dir: tempfile::TempDir,
    cwd: PathBuf,
}

impl Scratch {
    fn new() -> Scratch {
        let dir = tempfile::tempdir().expect("scratch directory");
        let cwd = dir.path().join("gridtrace");
        std::fs::create_dir(&cwd).unwrap();
        for name in ["scenes", "benches"] {
            std::os::unix::fs::symlink(root().join(name), cwd.join(name)).unwrap();
        }
        let shared = root().join("../shared");
        if shared.is_dir() {
            std::os::unix::fs::symlink(shared, dir.path().join("shared")).unwrap();
        }
        Scratch { _dir: dir, cwd }
    }
}

/// The output paths a gridtrace command names (`-o`, `--output`, `--aov KIND=PATH`, `--out`,
/// `--plots`, `--diff`).
fn outputs(args: &[String]) -> Vec<String> {
    let mut out = Vec::new();
    for (i, a) in args.iter().enumerate() {
        let (flag, inline) = match a.split_once('=') {
            Some((f, v)) if f.starts_with("--") => (f, Some(v.to_string())),
            _ => (a.as_str(), None),
        };
        if matches!(flag, "-o" | "--output" | "--out" | "--plots" | "--diff" | "--aov") {
            let Some(value) = inline.or_else(|| args.get(i + 1).cloned()) else { continue };
            let path = if flag == "--aov" { value.split_once('=').map(|(_, p)| p.to_string()) } else { Some(value) };
            out.extend(path);
        }
    }
    out
}

/// Copies a file, or the files of a directory, from one scratch directory to another.
fn copy_output(from: &Path, to: &Path) -> std::io::Result<()> {
    if from.is_dir() {
        std::fs::create_dir_all(to)?;
        for entry in std::fs::read_dir(from)? {
            let entry = entry?;
            copy_output(&entry.path(), &to.join(entry.file_name()))?;
        }
        Ok(())
    } else {
        if let Some(parent) = to.parent() {
            std::fs::create_dir_all(parent)?;
        }
        std::fs::copy(from, to).map(|_| ())
    }
}

/// Runs one gridtrace command of a shell block in `scratch`; the error says what went wrong.
fn run_gridtrace(runs: &mut Runs, scratch: &Scratch, env: &Env, args: &[String]) -> Result<(), String> {
    let (args, elided) = command_words(args);
    let shown = || format!("gridtrace {}", args.join(" "));
    if elided {
        return Err(format!("`{}` elides arguments: a shell block's commands are run, so mark it `measured`", shown()));
    }
    if args.len() < 2 {
        return Ok(());
    }
    if args.iter().any(|a| a.starts_with("../shared/models/")) && !root().join("../shared/models").is_dir() {
        runs.skipped.push(format!("`{}`: no ../shared/models beside the checkout", shown()));
        return Ok(());
    }
    for variant in variants(&args) {
        let written = outputs(&variant);
        if let Some(bad) = written.iter().find(|p| Path::new(p).is_absolute() || p.split('/').any(|c| c == "..")) {
            return Err(format!(
                "`{}` writes `{bad}` outside its working directory: use a relative path, or mark the block `measured`",
                shown()
            ));
        }
        let key = (env.clone(), variant.clone());
        if let Some((dir, files)) = runs.done.get(&key) {
            for f in files {
                copy_output(&dir.join(f), &scratch.cwd.join(f)).map_err(|e| format!("copying {f}: {e}"))?;
            }
            runs.reused += 1;
            continue;
        }
        let start = std::time::Instant::now();
        let out = Command::new(env!("CARGO_BIN_EXE_gridtrace"))
            .args(&variant)
            .envs(env.iter().map(|(k, v)| (k, v)))
            .current_dir(&scratch.cwd)
            .stdin(std::process::Stdio::null())
            .output()
            .expect("run gridtrace");
        let stderr = String::from_utf8_lossy(&out.stderr);
        if !out.status.success() {
            let no_adapter = variant.iter().any(|a| a == "--gpu") && stderr.contains("no GPU adapter");
            if no_adapter && std::env::var("CI").as_deref() != Ok("true") {
                runs.skipped.push(format!("`gridtrace {}`: {}", variant.join(" "), stderr.trim()));
                continue;
            }
            return Err(format!("`gridtrace {}` failed ({}): {}", variant.join(" "), out.status, stderr.trim()));
        }
        if let Some(missing) = written.iter().find(|p| !scratch.cwd.join(p).exists()) {
            return Err(format!("`gridtrace {}` succeeded but wrote no `{missing}`", variant.join(" ")));
        }
        println!("{:6.2} s  gridtrace {}", start.elapsed().as_secs_f64(), variant.join(" "));
        runs.ran += 1;
        runs.done.insert(key, (scratch.cwd.clone(), written));
    }
    Ok(())
}

/// Runs the commands of a document's shell blocks in a scratch directory of its own; returns the
/// directory (its outputs are copied from there for later documents) and the failures.
fn run_markdown(markdown: &str, runs: &mut Runs) -> (Scratch, Vec<String>) {
    let scratch = Scratch::new();
    let mut failures = Vec::new();
    for found in snippets(markdown).into_iter().filter(|f| f.run) {
        for (env, inv) in commands(&found.text) {
            let result = match &inv {
                Invocation::Gridtrace(args) => run_gridtrace(runs, &scratch, &env, args),
                Invocation::CargoRun(cargo, _) if cargo.iter().any(|a| a.starts_with("--features")) => {
                    Err("needs cargo features this test's binary was not built with: mark the block `measured`".into())
                }
                // `cargo run --release -- ARGS` runs the binary this test was built with.
                Invocation::CargoRun(_, args) => run_gridtrace(runs, &scratch, &env, args),
                // `cargo test` is what .ci/run runs; examples and benches are built by it.
                Invocation::Cargo(_) => Ok(()),
            };
            if let Err(e) = result {
                failures.push(format!("line {}: {e}", found.line));
            }
        }
    }
    (scratch, failures)
}

// ---------------------------------------------------------------------------------------------
// Links

/// GitHub's anchor of a heading.
fn slug(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric() || *c == ' ' || *c == '-' || *c == '_')
        .map(|c| if c == ' ' { '-' } else { c })
        .collect()
}

fn anchors(markdown: &str) -> BTreeSet<String> {
    let mut in_fence = false;
    let mut out = BTreeSet::new();
    for line in markdown.lines() {
        if line.trim_start().starts_with("```") {
            in_fence = !in_fence;
        } else if !in_fence && line.starts_with('#') {
            out.insert(slug(line.trim_start_matches('#')));
        }
    }
    out
}

/// The broken relative links (and anchors) of a Markdown file.
fn broken_links(file: &Path, markdown: &str) -> Vec<String> {
    let mut broken = Vec::new();
    let dir = file.parent().unwrap();
    let mut rest = markdown;
    while let Some(at) = rest.find("](") {
        let after = &rest[at + 2..];
        let Some(end) = after.find(')') else { break };
        let target = after[..end].split_whitespace().next().unwrap_or("");
        rest = &after[end..];
        if target.is_empty() || target.contains("://") || target.starts_with("mailto:") {
            continue;
        }
        let (path, anchor) = match target.split_once('#') {
            Some((p, a)) => (p, Some(a)),
            None => (target, None),
        };
        let resolved = if path.is_empty() { file.to_path_buf() } else { dir.join(path) };
        if !resolved.exists() {
            broken.push(format!("{target}: no file {}", resolved.display()));
            continue;
        }
        if let Some(anchor) = anchor {
            if resolved.extension().is_some_and(|e| e == "md") && !anchors(&read(&resolved)).contains(anchor) {
                broken.push(format!("{target}: no heading #{anchor} in {}", resolved.display()));
            }
        }
    }
    broken
}

// ---------------------------------------------------------------------------------------------
// The tests

#[test]
fn every_command_in_the_docs_parses() {
    let mut total = 0;
    let mut failures = Vec::new();
    for file in command_docs() {
        let (count, fails) = check_markdown(&read(&file));
        total += count;
        let name = file.strip_prefix(root()).unwrap().display().to_string();
        failures.extend(fails.into_iter().map(|f| format!("{name} {f}")));
    }
    assert!(failures.is_empty(), "{} stale command(s) in the docs:\n{}", failures.len(), failures.join("\n"));
    // The extractor must find the docs' commands, not pass on none.
    assert!(total >= 40, "only {total} commands found in the docs");
    println!("{total} commands checked");
}

#[test]
fn every_command_in_a_shell_block_runs() {
    let mut runs = Runs::default();
    let mut failures = Vec::new();
    // Scratch directories live until the end: later documents copy outputs from them.
    let mut scratches = Vec::new();
    for file in command_docs() {
        let name = file.strip_prefix(root()).unwrap().display().to_string();
        let (scratch, fails) = run_markdown(&read(&file), &mut runs);
        scratches.push(scratch);
        failures.extend(fails.into_iter().map(|f| format!("{name} {f}")));
    }
    assert!(failures.is_empty(), "{} doc command(s) fail when run:\n{}", failures.len(), failures.join("\n"));
    for s in &runs.skipped {
        eprintln!("not run here: {s}");
    }
    // Marking every block `measured` must not pass: the docs' cheap commands are run.
    let count = runs.ran + runs.reused + runs.skipped.len();
    assert!(count >= 20, "only {count} doc commands run");
    println!("{} doc commands run, {} reused, {} not run here", runs.ran, runs.reused, runs.skipped.len());
}

#[test]
fn every_relative_link_in_the_docs_resolves() {
    let mut broken = Vec::new();
    for file in linked_docs() {
        let name = file.strip_prefix(root()).unwrap().display().to_string();
        broken.extend(broken_links(&file, &read(&file)).into_iter().map(|b| format!("{name}: {b}")));
    }
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}

/// Whether `text` names `flag` as a whole word (`--output` but not `--output-dir`).
fn names(text: &str, flag: &str) -> bool {
    text.match_indices(flag).any(|(at, _)| {
        let after = text[at + flag.len()..].chars().next();
        let before = text[..at].chars().next_back();
        !after.is_some_and(|c| c.is_alphanumeric() || c == '-')
            && !before.is_some_and(|c| c.is_alphanumeric() || c == '-')
    })
}

#[test]
fn the_cli_reference_names_every_flag_of_every_subcommand() {
    let reference = read(&root().join("docs/cli.md"));
    let mut missing = Vec::new();
    for sub in subcommands() {
        if sub == "help" {
            continue;
        }
        assert!(reference.contains(&format!("gridtrace {sub}")), "docs/cli.md never shows `gridtrace {sub}`");
        for flag in flags_in_help(&help(&sub).unwrap()) {
            if flag.starts_with("--") && flag != "--help" && !names(&reference, &flag) {
                missing.push(format!("{sub} {flag}"));
            }
        }
    }
    assert!(missing.is_empty(), "docs/cli.md does not document: {missing:?}");
}

#[test]
fn the_readme_test_command_is_what_ci_runs() {
    let readme = read(&root().join("README.md"));
    let ci = read(&root().join(".ci/run"));
    let command = "cargo test --release --locked";
    let in_readme_block = snippets(&readme).iter().any(|f| f.text == command);
    assert!(in_readme_block, "README.md shows no `{command}` line");
    assert!(ci.lines().any(|l| l.trim() == command), ".ci/run does not run `{command}`");
}

#[test]
fn the_readme_is_a_front_door() {
    let lines = read(&root().join("README.md")).lines().count();
    assert!(lines <= 160, "README.md has {lines} lines; the manual belongs in docs/");
}

// The checker itself: it must catch what it is there to catch.

#[test]
fn the_checker_finds_commands_in_blocks_and_spans_across_lines() {
    let md = "Text `gridtrace render scenes/cornell-box.gltf -o x.png\n--width 8` more.\n\n\
              ```sh\nRAYON_NUM_THREADS=1 /usr/bin/time -f \"%U %S\" gridtrace compare a.png \\\n  b.png --json\n\
              bash x && cargo run --release -- bench benches/sweep-quick.json\n```\n`--spp N` is no command.\n";
    let found: Vec<Invocation> = snippets(md).iter().flat_map(|f| invocations(&f.text)).collect();
    let v = |s: &str| s.split(' ').map(String::from).collect::<Vec<_>>();
    let g = |s: &str| Invocation::Gridtrace(v(s));
    assert_eq!(
        found,
        vec![
            g("render scenes/cornell-box.gltf -o x.png --width 8"),
            g("compare a.png b.png --json"),
            Invocation::CargoRun(v("run --release"), v("bench benches/sweep-quick.json")),
        ]
    );
    assert_eq!(snippets(md)[0].line, 1);
    assert_eq!(check_markdown(md), (3, vec![]));
}

#[test]
fn the_checker_refuses_a_made_up_flag_a_bad_value_and_a_missing_input() {
    let bad = [
        ("`gridtrace render scenes/cornell-box.gltf -o x.png --made-up-flag`", "no flag `--made-up-flag`"),
        ("`gridtrace render scenes/cornell-box.gltf -o x.png --width wide`", "does not parse"),
        ("`gridtrace render scenes/cornell-box.gltf -o x.png --mailbox on|sometimes`", "does not parse"),
        ("`gridtrace render scenes/cornell-box.gltf -o x.png --cpu --gpu`", "does not parse"),
        ("`gridtrace render scenes/cornell-box.gltf`", "does not parse"),
        ("`gridtrace render scenes/no-such-scene.gltf -o x.png`", "does not exist"),
        ("`gridtrace rendr scenes/cornell-box.gltf -o x.png`", "not a subcommand"),
        ("`gridtrace render ... --made-up-flag`", "no flag"),
        ("```sh\ncargo run --release -- bench benches/sweep-none.json\n```", "does not exist"),
        ("`cargo run --release --example no_such_example -- x`", "no example"),
        ("`cargo test --release --test no_such_test`", "no test"),
        ("`cargo run --release --features no-such-feature -- render x.glb -o x.png`", "no feature"),
    ];
    for (md, why) in bad {
        let (count, failures) = check_markdown(md);
        assert_eq!(count, 1, "{md}");
        assert_eq!(failures.len(), 1, "{md} was accepted");
        assert!(failures[0].contains(why), "{md}: {}", failures[0]);
    }
    // The same commands done right pass.
    let good = "`gridtrace render scenes/cornell-box.gltf -o x.png --width 8 --mailbox on|off --cpu|--gpu`\n\n\
                `gridtrace render ... --gpu -v`\n\n`cargo test --release --test docs`\n";
    assert_eq!(check_markdown(good), (3, vec![]));
}

#[test]
fn the_link_checker_refuses_a_missing_file_and_a_missing_heading() {
    let file = root().join("README.md");
    let md = "[ok](docs/cli.md) [gone](docs/no-such-page.md) [web](https://example.com/x)\n\
              [anchor](docs/cli.md#no-such-heading) ![img](docs/no-such.png)\n";
    let broken = broken_links(&file, md);
    assert_eq!(broken.len(), 3, "{broken:?}");
    assert!(broken[0].starts_with("docs/no-such-page.md"));
    assert!(broken[1].contains("no heading #no-such-heading"));
    assert_eq!(slug("`--stats`: the fields"), "--stats-the-fields");
    assert!(names("`-o, --output PATH`", "--output") && !names("`--output-dir`", "--output"));
}

#[test]
fn the_runner_runs_shell_blocks_and_refuses_what_fails() {
    let ok = "```sh\ngridtrace render scenes/cornell-box.gltf -o a.png --width 8 --height 8 --spp 1|4\n\
              RAYON_NUM_THREADS=1 gridtrace compare a.png a.png --json\n```\n\n\
              ```sh measured\ngridtrace render MODEL -o /tmp/x.png\n```\n\n\
              ```text\ngridtrace render SCENE -o OUT\n```\n\n`gridtrace render MODEL -o m.png`\n";
    let run: Vec<bool> = snippets(ok).iter().map(|f| f.run).collect();
    assert_eq!(run, [true, true, false, false, false]);
    let mut runs = Runs::default();
    let (_scratch, failures) = run_markdown(ok, &mut runs);
    assert!(failures.is_empty(), "{failures:?}");
    assert_eq!(runs.ran, 3, "both alternatives and the compare");
    // The same command for another document: its output is copied, not made again.
    let (scratch, failures) = run_markdown(
        "```sh\ngridtrace render scenes/cornell-box.gltf -o a.png --width 8 --height 8 --spp 4\n```\n",
        &mut runs,
    );
    assert!(failures.is_empty() && runs.reused == 1 && scratch.cwd.join("a.png").exists(), "{failures:?}");
    let bad = [
        ("gridtrace render scenes/cornell-box.gltf -o a.png --width 8 --spp 0", "failed"),
        ("gridtrace render MODEL -o a.png --width 8", "failed"),
        ("gridtrace compare a.png b.png", "failed"),
        ("gridtrace render scenes/cornell-box.gltf -o /tmp/gridtrace-docs-a.png --width 8", "outside its working"),
        ("gridtrace render ... --width 8", "elides"),
        ("cargo run --release --features embree -- bench benches/sweep-embree.json", "features"),
    ];
    for (command, why) in bad {
        let (_scratch, failures) = run_markdown(&format!("```sh\n{command}\n```\n"), &mut Runs::default());
        assert_eq!(failures.len(), 1, "{command} was accepted");
        assert!(failures[0].contains(why), "{command}: {}", failures[0]);
    }
    assert_eq!(
        outputs(&words("render s.gltf -o c.exr --aov depth=d.pfm --aov=prim=p.pfm --out r.jsonl --plots p")),
        ["c.exr", "d.pfm", "p.pfm", "r.jsonl", "p"]
    );
}
