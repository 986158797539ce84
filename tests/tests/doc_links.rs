//! Every relative link in `README.md` and `docs/*.md` resolves: the file or folder it names
//! exists inside the repository, and a `#anchor` into a markdown file (or into the page itself)
//! names one of its headings, slugged as GitHub does (lowercase, punctuation other than `-` and
//! `_` dropped, each space a `-`, a repeated heading suffixed `-1`, `-2`, ...). Links inside code
//! (fenced blocks and inline code spans) are not links; `http:`, `mailto:` and other links with
//! a scheme are not checked. No process is started.

use std::collections::HashMap;
use std::fs;
use std::path::{Component, Path, PathBuf};

fn repo_root() -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    root.canonicalize()
        .unwrap_or_else(|e| panic!("{}: {e}", root.display()))
}

/// `README.md` and every `docs/*.md`, relative to the repository root, in a stable order.
fn markdown_files(root: &Path) -> Vec<PathBuf> {
    let mut files = vec![PathBuf::from("README.md")];
    let mut docs: Vec<PathBuf> = fs::read_dir(root.join("docs"))
        .expect("docs/ exists")
        .map(|e| e.expect("a docs/ entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "md"))
        .map(|p| PathBuf::from("docs").join(p.file_name().unwrap()))
        .collect();
    docs.sort();
    files.extend(docs);
    files
}

/// The lines of `text` outside fenced code blocks (``` or ~~~, up to three spaces of
/// indentation, closed by a fence of the same character at least as long), with their line
/// numbers (1-based).
fn prose_lines(text: &str) -> Vec<(usize, &str)> {
    let mut out = Vec::new();
    let mut fence: Option<(char, usize)> = None;
    for (i, line) in text.lines().enumerate() {
        let indent = line.len() - line.trim_start_matches(' ').len();
        let t = line.trim_start_matches(' ');
        let run = |c: char| t.chars().take_while(|&x| x == c).count();
        match fence {
            Some((c, n)) => {
                if indent <= 3 && run(c) >= n && t.trim_start_matches(c).trim().is_empty() {
                    fence = None;
                }
            }
            None => {
                let opener = ['`', '~'].into_iter().find(|&c| run(c) >= 3);
                match opener {
                    Some(c) if indent <= 3 => fence = Some((c, run(c))),
                    _ => out.push((i + 1, line)),
                }
            }
        }
    }
    out
}

/// `s` with the contents of every inline code span replaced by spaces (the backticks kept), so
/// that nothing inside code reads as a link. A span may cross line breaks; a backtick run that
/// is never closed is literal text.
fn mask_code_spans(s: &str) -> String {
    let chars: Vec<char> = s.chars().collect();
    let mut out = chars.clone();
    let run_at = |i: usize| chars[i..].iter().take_while(|&&c| c == '`').count();
    let mut i = 0;
    while i < chars.len() {
        if chars[i] != '`' {
            i += 1;
            continue;
        }
        let n = run_at(i);
        let mut j = i + n;
        let mut close = None;
        while j < chars.len() {
            if chars[j] == '`' {
                let m = run_at(j);
                if m == n {
                    close = Some(j);
                    break;
                }
                j += m;
            } else {
                j += 1;
            }
        }
        match close {
            Some(j) => {
                for c in &mut out[i + n..j] {
                    if *c != '\n' {
                        *c = ' ';
                    }
                }
                i = j + n;
            }
            None => i += n,
        }
    }
    out.into_iter().collect()
}

/// The destination of every inline link and image (`[text](dest)`, `![alt](dest "title")`,
/// `[text](<dest>)`) and of every reference definition (`[label]: dest`) in the prose of
/// `text`, with its line number.
fn link_targets(text: &str) -> Vec<(usize, String)> {
    let lines = prose_lines(text);
    let joined: String = lines.iter().map(|(_, l)| format!("{l}\n")).collect();
    let masked: Vec<char> = mask_code_spans(&joined).chars().collect();
    let line_of = |pos: usize| {
        let k = masked[..pos].iter().filter(|&&c| c == '\n').count();
        lines[k].0
    };
    let mut out = Vec::new();
    let mut i = 0;
    while i + 1 < masked.len() {
        if masked[i] == ']' && masked[i + 1] == '(' {
            // The destination runs to the parenthesis that balances the opening one.
            let start = i + 2;
            let (mut depth, mut j) = (1usize, start);
            while j < masked.len() && masked[j] != '\n' {
                match masked[j] {
                    '(' => depth += 1,
                    ')' => {
                        depth -= 1;
                        if depth == 0 {
                            break;
                        }
                    }
                    _ => {}
                }
                j += 1;
            }
            if j < masked.len() && masked[j] == ')' {
                let raw: String = masked[start..j].iter().collect();
                let raw = raw.trim();
                let dest = if let Some(rest) = raw.strip_prefix('<') {
                    rest.split('>').next().unwrap_or("").to_string()
                } else {
                    raw.split_whitespace().next().unwrap_or("").to_string()
                };
                out.push((line_of(i), dest));
                i = j;
            }
        }
        i += 1;
    }
    // Reference definitions: `[label]: dest` at the start of a line.
    for (n, line) in &lines {
        let masked_line = mask_code_spans(line);
        let t = masked_line.trim_start();
        if line.len() - line.trim_start().len() > 3 || !t.starts_with('[') || t.starts_with("[^") {
            continue;
        }
        if let Some(end) = t.find("]:") {
            if let Some(dest) = t[end + 2..].split_whitespace().next() {
                let dest = dest.trim_start_matches('<').trim_end_matches('>');
                out.push((*n, dest.to_string()));
            }
        }
    }
    out
}

/// GitHub's anchor for a heading's text: inline links reduced to their text, lowercase, every
/// character but letters, digits, `-`, `_` and spaces dropped, each space a `-`.
fn slug(heading: &str) -> String {
    // `[text](dest)` renders as `text`: drop the `(dest)` after a `]`.
    let mut text = String::new();
    let mut chars = heading.chars().peekable();
    while let Some(c) = chars.next() {
        if c == ']' && chars.peek() == Some(&'(') {
            let mut depth = 0;
            for d in chars.by_ref() {
                match d {
                    '(' => depth += 1,
                    ')' => {
                        depth -= 1;
                        if depth == 0 {
                            break;
                        }
                    }
                    _ => {}
                }
            }
            continue;
        }
        text.push(c);
    }
    text.trim()
        .to_lowercase()
        .chars()
        .filter(|&c| c.is_alphanumeric() || c == '-' || c == '_' || c == ' ')
        .map(|c| if c == ' ' { '-' } else { c })
        .collect()
}

/// The anchors of every ATX heading (`#` to `######`) of a markdown text, outside code blocks,
/// repeated slugs numbered as GitHub numbers them.
fn anchors(text: &str) -> Vec<String> {
    let mut seen: HashMap<String, usize> = HashMap::new();
    let mut out = Vec::new();
    for (_, line) in prose_lines(text) {
        if line.len() - line.trim_start_matches(' ').len() > 3 {
            continue;
        }
        let t = line.trim_start_matches(' ');
        let level = t.chars().take_while(|&c| c == '#').count();
        if !(1..=6).contains(&level) {
            continue;
        }
        let rest = &t[level..];
        if !(rest.is_empty() || rest.starts_with(' ') || rest.starts_with('\t')) {
            continue;
        }
        // A closing sequence of `#`s is not part of the heading.
        let mut rest = rest.trim();
        let stripped = rest.trim_end_matches('#');
        if stripped.is_empty() || stripped.ends_with(' ') {
            rest = stripped.trim_end();
        }
        let base = slug(rest);
        let n = seen.entry(base.clone()).or_insert(0);
        out.push(if *n == 0 {
            base.clone()
        } else {
            format!("{base}-{n}")
        });
        *n += 1;
    }
    out
}

/// Whether a link destination has a scheme (`https:`, `mailto:`, ...): not a relative link.
fn has_scheme(dest: &str) -> bool {
    match dest.find(':') {
        Some(k) => {
            let s = &dest[..k];
            !s.is_empty()
                && s.chars().next().unwrap().is_ascii_alphabetic()
                && s.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "+.-".contains(c))
        }
        None => false,
    }
}

/// `%XX` escapes decoded (a link to `a%20b.md` names `a b.md`).
fn percent_decode(s: &str) -> String {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' && i + 2 < bytes.len() {
            let hex = std::str::from_utf8(&bytes[i + 1..i + 3]).unwrap_or("");
            if let Ok(b) = u8::from_str_radix(hex, 16) {
                out.push(b);
                i += 3;
                continue;
            }
        }
        out.push(bytes[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// `path` with `.` and `..` resolved lexically; `None` if it climbs above its start.
fn normalise(path: &Path) -> Option<PathBuf> {
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                if !out.pop() {
                    return None;
                }
            }
            Component::Normal(p) => out.push(p),
            Component::RootDir | Component::Prefix(_) => return None,
        }
    }
    Some(out)
}

/// The broken links of one markdown file (`file` relative to `root`, with contents `text`),
/// each as `file:line: dest: why`.
fn broken_links(root: &Path, file: &Path, text: &str) -> Vec<String> {
    let dir = file.parent().unwrap_or(Path::new(""));
    let mut broken = Vec::new();
    let mut anchor_cache: HashMap<PathBuf, Vec<String>> = HashMap::new();
    for (line, dest) in link_targets(text) {
        let mut fail =
            |why: String| broken.push(format!("{}:{line}: {dest}: {why}", file.display()));
        if dest.is_empty() {
            fail("empty link".into());
            continue;
        }
        if has_scheme(&dest) || dest.starts_with("//") {
            continue;
        }
        let (path_part, anchor) = match dest.split_once('#') {
            Some((p, a)) => (p, Some(a)),
            None => (dest.as_str(), None),
        };
        let path_part = path_part.split('?').next().unwrap_or("");
        let target = if path_part.is_empty() {
            file.to_path_buf()
        } else if path_part.starts_with('/') {
            fail("absolute path: links must be relative to the page".into());
            continue;
        } else {
            match normalise(&dir.join(percent_decode(path_part))) {
                Some(t) => t,
                None => {
                    fail("leads out of the repository".into());
                    continue;
                }
            }
        };
        let full = root.join(&target);
        if !full.exists() {
            fail(format!("{} does not exist", target.display()));
            continue;
        }
        let Some(anchor) = anchor else { continue };
        if full.is_dir() || full.extension().is_none_or(|x| x != "md") {
            continue;
        }
        let headings = anchor_cache.entry(target.clone()).or_insert_with(|| {
            if target == file {
                anchors(text)
            } else {
                anchors(&fs::read_to_string(&full).unwrap_or_default())
            }
        });
        let anchor = percent_decode(anchor);
        if !headings.contains(&anchor) {
            fail(format!("no heading #{anchor} in {}", target.display()));
        }
    }
    broken
}

#[test]
fn every_relative_link_in_the_readme_and_docs_resolves() {
    let root = repo_root();
    let files = markdown_files(&root);
    assert!(
        files.len() > 1,
        "no docs/*.md found under {}",
        root.display()
    );
    let mut broken = Vec::new();
    let mut links = 0;
    for file in &files {
        let text = fs::read_to_string(root.join(file))
            .unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        links += link_targets(&text).len();
        broken.extend(broken_links(&root, file, &text));
    }
    assert!(links > 0, "no links found: the parser is broken");
    assert!(
        broken.is_empty(),
        "{} broken link(s) in README.md and docs/*.md:\n{}",
        broken.len(),
        broken.join("\n")
    );
}

#[test]
fn slugs_follow_githubs_rules() {
    assert_eq!(slug("Table I"), "table-i");
    assert_eq!(
        slug("Campaigns on many machines: `--shard K/N` and `campaign-merge`"),
        "campaigns-on-many-machines---shard-kn-and-campaign-merge"
    );
    assert_eq!(
        slug("gpc-mpc — robust stochastic MPC"),
        "gpc-mpc--robust-stochastic-mpc"
    );
    assert_eq!(slug("`[[constraint]]`"), "constraint");
    assert_eq!(
        slug("Section IV.B: the reference"),
        "section-ivb-the-reference"
    );
    assert_eq!(slug("Damping 20% off"), "damping-20-off");
    assert_eq!(
        slug("snake_case and [a link](x.md)"),
        "snake_case-and-a-link"
    );
    assert_eq!(
        anchors("# A\n## A\n```\n# not a heading\n```\n### A ###\n#no\n"),
        ["a", "a-1", "a-2"]
    );
}

#[test]
fn a_broken_file_or_anchor_is_reported_and_code_is_not_a_link() {
    let root = repo_root();
    let text = "\
# Here

[fine](docs/configuration.md) and [fine too](docs/configuration.md#constraint), [here](#here),
![missing](docs/no-such-figure.svg), [bad anchor](docs/configuration.md#no-such-heading),
[bad local anchor](#nowhere), [outside](../elsewhere.md), [web](https://example.com/x.md),
`[in code](no-such-file.md)` and a span `over
two lines [x](no-such-file.md)`.

```sh
echo [in a block](no-such-file.md)
```
";
    let broken = broken_links(&root, Path::new("README.md"), text);
    let expect = [
        "docs/no-such-figure.svg",
        "docs/configuration.md#no-such-heading",
        "#nowhere",
        "../elsewhere.md",
    ];
    assert_eq!(broken.len(), expect.len(), "{broken:#?}");
    for (b, e) in broken.iter().zip(expect) {
        assert!(b.contains(&format!(": {e}: ")), "{b} should be about {e}");
    }
}
