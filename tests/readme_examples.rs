//! What README.md and deploy/README.md show works as they say, checked without running
//! anything: users copy these commands and files, and a renamed flag, a value no longer
//! accepted or an example that no longer parses is a broken product no other test notices.
//!
//! - Each ```toml block loads as what it is: a mock-bus fault script (`[[fault]]`), a scenario
//!   (with `[[disturbance]]`, `name` or `force_at_m`; a fragment gets the keys a whole file
//!   needs), or else a daemon configuration, with the checks `aadc sim` and `aadc run` make.
//! - Each `aadc`, `aadc-sitl` and `dxl-mockbus` command of a shell or YAML block (options in
//!   `[…]` taken as given) parses whole with the binary's own parser.
//! - Each such command in the prose names its subcommand, and every flag it names exists
//!   there and takes the value written after it (placeholders such as `FILE` or `K/N` aside;
//!   `a|b` is each of a and b); the values of `--set`, `--family-set`, `--param`, and an
//!   existing `--config` or `--scenario` file, go through the checks the commands make.
//! - Each inline `section.key = value` loads into the configuration.
//! - Each path into the repository that the prose names exists.

use std::path::{Path, PathBuf};

use aadc::config::Config;
use aadc::core::CoreSettings;
use aadc::sim::runner::Setup;
use aadc::sim::sweep::family::Family;
use aadc::sim::sweep::settings;
use clap::{CommandFactory, Parser};
use sitl::scenario::Scenario;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The two READMEs, by their path from the repository's root.
fn readmes() -> Vec<(&'static str, String)> {
    ["README.md", "deploy/README.md"]
        .into_iter()
        .map(|f| (f, std::fs::read_to_string(root().join(f)).unwrap()))
        .collect()
}

/// A fenced block: its language, the line its first line of text is on, its text.
struct Block {
    lang: String,
    line: usize,
    text: String,
}

/// The fenced blocks of `markdown`, and the text outside them (blocks blanked, lines kept).
fn split_blocks(markdown: &str) -> (Vec<Block>, String) {
    let (mut blocks, mut prose) = (Vec::new(), String::new());
    let mut open: Option<Block> = None;
    for (i, line) in markdown.lines().enumerate() {
        let fence = line.trim_start().strip_prefix("```");
        match (fence, open.take()) {
            (Some(lang), None) => {
                open = Some(Block {
                    lang: lang.trim().to_string(),
                    line: i + 2,
                    text: String::new(),
                })
            }
            (Some(_), Some(block)) => blocks.push(block),
            (None, Some(mut block)) => {
                block.text.push_str(line);
                block.text.push('\n');
                open = Some(block);
            }
            (None, None) => prose.push_str(line),
        }
        prose.push('\n');
    }
    (blocks, prose)
}

/// The inline code spans of `prose` with their line, a span across lines joined by spaces;
/// a ``double-backtick`` span may hold single backticks.
fn spans(prose: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    let mut rest = prose;
    let mut line = 1;
    while let Some(at) = rest.find('`') {
        line += rest[..at].matches('\n').count();
        let ticks = if rest[at..].starts_with("``") { 2 } else { 1 };
        let body = &rest[at + ticks..];
        let Some(end) = body.find(&"``"[..ticks]) else {
            break;
        };
        out.push((line, body[..end].replace('\n', " ").trim().to_string()));
        line += body[..end].matches('\n').count();
        rest = &body[end + ticks..];
    }
    out
}

/// A word of a shell command: its text, and whether it was quoted.
struct Word {
    text: String,
    quoted: bool,
}

/// `line` split as a shell splits it (quotes removed, `#` comments dropped).
fn words(line: &str) -> Vec<Word> {
    let mut out = Vec::new();
    let mut chars = line.chars().peekable();
    while let Some(&c) = chars.peek() {
        if c.is_whitespace() {
            chars.next();
            continue;
        }
        if c == '#' {
            break;
        }
        let (mut text, mut quoted, mut bracket) = (String::new(), false, false);
        while let Some(&c) = chars.peek() {
            if c.is_whitespace() {
                break;
            }
            chars.next();
            let at_end = chars.peek().is_none_or(|n| n.is_whitespace());
            match c {
                '\'' | '"' => {
                    quoted = true;
                    for q in chars.by_ref() {
                        if q == c {
                            break;
                        }
                        text.push(q);
                    }
                }
                // `[--config FILE]`: an option shown as optional is taken as given; a
                // bracket of the word's own (`w2=[0.3]`) stays.
                '[' if text.is_empty() && !quoted => {}
                ']' if at_end && !bracket => {}
                _ => {
                    bracket |= c == '[';
                    text.push(c);
                }
            }
        }
        if !text.is_empty() || quoted {
            out.push(Word { text, quoted });
        }
    }
    out
}

const PROGRAMS: [&str; 3] = ["aadc", "aadc-sitl", "dxl-mockbus"];

/// One command of a README: the program, its arguments, where it is, and whether it is a
/// whole command to parse (from a block) or a mention in the prose.
struct Cmd {
    program: String,
    args: Vec<Word>,
    at: String,
    whole: bool,
}

/// The commands of the project's programs in `line`: at a program's name, or after
/// `cargo run [--bin NAME] --`, up to `&&`, `;`, `|` or a redirection; a quoted word that is
/// itself such a command (`--wrap 'aadc …'`) is one too.
fn commands_in(line: &str, at: &str, whole: bool) -> Vec<Cmd> {
    let ws = words(line);
    let mut out = Vec::new();
    let mut i = 0;
    while i < ws.len() {
        let w = &ws[i].text;
        let start = if w == "cargo" && ws.get(i + 1).is_some_and(|n| n.text == "run") {
            let dashes = ws[i..].iter().position(|w| w.text == "--").map(|p| i + p);
            let bin = ws[i..]
                .windows(2)
                .find(|p| p[0].text == "--bin")
                .map_or("aadc".to_string(), |p| p[1].text.clone());
            dashes.map(|d| (bin, d + 1))
        } else if PROGRAMS.contains(&w.as_str()) && !option_value(&ws[..i]) {
            Some((w.clone(), i + 1))
        } else {
            if ws[i].quoted && w.contains(' ') {
                out.extend(commands_in(w, at, whole));
            }
            None
        };
        let Some((program, first)) = start else {
            i += 1;
            continue;
        };
        let end = ws[first..]
            .iter()
            .position(|w| ["&&", ";", "|", ">", "2>"].contains(&w.text.as_str()))
            .map_or(ws.len(), |p| first + p);
        let args = ws[first..end]
            .iter()
            .map(|w| Word {
                // A shell variable (`$SLURM_ARRAY_TASK_ID`) stands for a number here.
                text: shell_vars_as_one(&w.text),
                quoted: w.quoted,
            })
            .collect();
        out.push(Cmd {
            program,
            args,
            at: at.to_string(),
            whole,
        });
        i = end;
    }
    out
}

/// Whether the word after `before` is an option's value (`cargo bench -p aadc`,
/// `journalctl -u aadc`), not a program.
fn option_value(before: &[Word]) -> bool {
    before.last().is_some_and(|w| {
        let t = w.text.as_str();
        (t.len() == 2 && t.starts_with('-')) || t == "--package" || t == "--bin"
    })
}

fn shell_vars_as_one(text: &str) -> String {
    let mut out = String::new();
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        if c == '$'
            && chars
                .peek()
                .is_some_and(|n| n.is_ascii_uppercase() || *n == '{')
        {
            while chars
                .peek()
                .is_some_and(|n| n.is_ascii_uppercase() || *n == '_' || *n == '{' || *n == '}')
            {
                chars.next();
            }
            out.push('1');
        } else {
            out.push(c);
        }
    }
    out
}

/// Every command of the project's programs in both READMEs.
fn commands() -> Vec<Cmd> {
    let mut out = Vec::new();
    for (file, text) in readmes() {
        let (blocks, prose) = split_blocks(&text);
        for b in &blocks {
            match b.lang.as_str() {
                "sh" => {
                    // Continuation lines joined; each line a command line.
                    let joined = b.text.replace("\\\n", " ");
                    for (k, line) in joined.lines().enumerate() {
                        let at = format!("{file}:{} (block)", b.line + k);
                        out.extend(commands_in(line, &at, true));
                    }
                }
                "yaml" => {
                    for (k, line) in b.text.lines().enumerate() {
                        let at = format!("{file}:{} (block)", b.line + k);
                        for quoted in line.split('"').skip(1).step_by(2) {
                            out.extend(commands_in(&format!("'{quoted}'"), &at, true));
                        }
                    }
                }
                _ => {}
            }
        }
        for (line, span) in spans(&prose) {
            out.extend(commands_in(&span, &format!("{file}:{line}"), false));
        }
    }
    out
}

fn is_caps(s: &str) -> bool {
    s.starts_with(|c: char| c.is_ascii_uppercase())
        && s.chars()
            .all(|c| c.is_ascii_uppercase() || c.is_ascii_digit() || c == '_')
}

/// A word that stands for a value the reader fills in: `FILE`, `DIR`, `K/N`, `Q1,Q2,Q3,Q4`,
/// `NAME=VALUE`, `FLIGHT.csv`, `simN`, `…`.
fn is_placeholder(word: &str) -> bool {
    if word.contains('…') || word.contains("...") || word.contains('<') {
        return true;
    }
    if let Some((_, value)) = word.split_once('=') {
        return is_caps(value);
    }
    let first = word.split([',', '/', '.']).next().unwrap_or("");
    is_caps(first)
        || word
            .chars()
            .zip(word.chars().skip(1))
            .any(|(a, b)| a.is_ascii_lowercase() && b.is_ascii_uppercase())
}

/// The parser each program runs, built.
fn parser(program: &str) -> clap::Command {
    let mut cmd = match program {
        "aadc" => aadc::cli::Cli::command(),
        "aadc-sitl" => aadc::cli::sitl::Args::command(),
        "dxl-mockbus" => dynamixel::mock::cli::Args::command(),
        other => panic!("no parser for {other}"),
    };
    cmd.build();
    cmd
}

/// Parses a whole command with the program's own derive, as the binary does.
fn parse_whole(program: &str, args: &[String]) -> Result<(), clap::Error> {
    let argv = std::iter::once(program.to_string()).chain(args.iter().cloned());
    match program {
        "aadc" => aadc::cli::Cli::try_parse_from(argv).map(drop),
        "aadc-sitl" => aadc::cli::sitl::Args::try_parse_from(argv).map(drop),
        "dxl-mockbus" => dynamixel::mock::cli::Args::try_parse_from(argv).map(drop),
        other => panic!("no parser for {other}"),
    }
}

/// A command's subcommand path (`aadc sweep diff`) and the flags it names, each with the
/// value written after it.
type Named = (Vec<String>, Vec<(String, String)>);

/// The flags `cmd` names with the values written after them, checked against `parser`:
/// the subcommand path, then each flag's existence and each concrete value's parse.
fn check_flags(cmd: &Cmd) -> Result<Named, String> {
    let mut here = parser(&cmd.program);
    let mut path = vec![cmd.program.clone()];
    let mut i = 0;
    while let Some(w) = cmd.args.get(i) {
        let Some(sub) = here.find_subcommand(&w.text).cloned() else {
            break;
        };
        path.push(w.text.clone());
        here = sub;
        i += 1;
    }
    let name = path.join(" ");
    let mut flags = Vec::new();
    while let Some(w) = cmd.args.get(i) {
        i += 1;
        let Some(flag) = w.text.strip_prefix("--").filter(|_| !w.quoted) else {
            continue;
        };
        let (flag, inline) = match flag.split_once('=') {
            Some((f, v)) => (f, Some(v.to_string())),
            None => (flag, None),
        };
        if flag.is_empty() || flag == "help" || flag == "version" {
            continue;
        }
        let arg = here
            .get_arguments()
            .find(|a| a.get_long() == Some(flag))
            .ok_or_else(|| format!("`--{flag}` is not a flag of `{name}`"))?;
        if !arg.get_action().takes_values() {
            continue;
        }
        let value = match inline {
            Some(v) => v,
            None => match cmd.args.get(i) {
                Some(v) => {
                    i += 1;
                    v.text.clone()
                }
                // A flag named in a sentence (`dxl-mockbus --record FILE`'s flag alone).
                None if !cmd.whole => continue,
                None => return Err(format!("`{name} --{flag}` has no value")),
            },
        };
        for alternative in value.split('|').filter(|v| !is_placeholder(v)) {
            takes(&here, flag, alternative)
                .map_err(|e| format!("`{name} --{flag} {alternative}`: {e}"))?;
        }
        flags.push((flag.to_string(), value));
    }
    Ok((path, flags))
}

/// Whether `--flag value` parses on `cmd` (which may still miss its required arguments).
fn takes(cmd: &clap::Command, flag: &str, value: &str) -> Result<(), clap::Error> {
    use clap::error::ErrorKind::*;
    let argv = [
        cmd.get_name().to_string(),
        format!("--{flag}"),
        value.to_string(),
    ];
    match cmd.clone().try_get_matches_from(argv) {
        Err(e)
            if !matches!(
                e.kind(),
                MissingRequiredArgument | MissingSubcommand | ArgumentConflict
            ) =>
        {
            Err(e)
        }
        _ => Ok(()),
    }
}

/// The checks the commands make of the values they take: `--set` on the daemon's
/// configuration, `--family-set` on the family, `--param` on the simulated autopilot, and a
/// `--config` or `--scenario` file that is in the repository.
fn check_values(path: &[String], flags: &[(String, String)]) -> Result<(), String> {
    let concrete = |name: &str| -> Vec<String> {
        flags
            .iter()
            .filter(|(f, v)| f == name && !v.contains('|') && !is_placeholder(v))
            .map(|(_, v)| v.clone())
            .collect()
    };
    // A file of the repository (not `/etc/aadc/aadc.toml`, which is the vehicle's).
    let in_repo = |f: &String| !f.starts_with('/') && root().join(f).exists();
    let config = match concrete("config")
        .into_iter()
        .find(in_repo)
        .map(|c| root().join(c))
    {
        Some(file) => Config::load(&file).map_err(|e| format!("--config: {e}"))?,
        None => Config::default(),
    };
    let sets = concrete("set");
    if path == ["aadc", "sweep"] && !sets.is_empty() {
        settings::apply(&config, &sets, "the configuration", |t, o| {
            Ok(Config::from_toml_str(t, o)?)
        })
        .map_err(|e| format!("--set: {e:#}"))?;
    }
    let family_sets = concrete("family-set");
    if !family_sets.is_empty() {
        let name = concrete("family")
            .into_iter()
            .next()
            .unwrap_or("random".into());
        let family = Family::preset(&name).unwrap_or_else(|| Family::preset("random").unwrap());
        settings::apply(&family, &family_sets, "the family", Family::from_toml)
            .map_err(|e| format!("--family-set: {e:#}"))?;
    }
    let scenario_file = concrete("scenario").into_iter().find(in_repo);
    let params = concrete("param");
    if scenario_file.is_some() || !params.is_empty() {
        let mut scenario = match &scenario_file {
            Some(f) => Scenario::from_file(&root().join(f)).map_err(|e| format!("{f}: {e}"))?,
            None => Scenario::builtin("sim2").unwrap(),
        };
        if let Some(c) = concrete("controller").into_iter().next() {
            scenario.controller = c.parse().map_err(|e| format!("--controller: {e}"))?;
        }
        let kind: sitl::mav::AutopilotKind = concrete("autopilot-kind")
            .into_iter()
            .next()
            .unwrap_or("px4".into())
            .parse()
            .map_err(|e| format!("--autopilot-kind: {e}"))?;
        Setup::with_config(&scenario, &config)
            .and_then(|s| s.with_autopilot_kind(kind, &params))
            .map_err(|e| format!("{e:#}"))?;
    }
    Ok(())
}

#[test]
fn every_command_parses_and_names_only_flags_that_exist() {
    let cmds = commands();
    let whole = cmds.iter().filter(|c| c.whole).count();
    assert!(
        whole >= 25 && cmds.len() >= 150,
        "the READMEs' commands were not found: {whole} whole, {} in all",
        cmds.len()
    );
    let mut problems = Vec::new();
    let mut checked = 0;
    for cmd in &cmds {
        let texts: Vec<String> = cmd.args.iter().map(|w| w.text.clone()).collect();
        let outcome = check_flags(cmd).and_then(|(path, flags)| {
            // A bare `aadc` (the program's name in a sentence) names nothing to check.
            if path.len() == 1 && cmd.program == "aadc" {
                return Ok(());
            }
            checked += 1;
            check_values(&path, &flags)?;
            if cmd.whole && !texts.iter().any(|t| is_placeholder(t)) {
                parse_whole(&cmd.program, &texts).map_err(|e| e.render().to_string())?;
            }
            Ok(())
        });
        if let Err(e) = outcome {
            problems.push(format!(
                "{}: `{} {}`: {e}",
                cmd.at,
                cmd.program,
                texts.join(" ")
            ));
        }
    }
    assert!(checked >= 100, "only {checked} commands checked");
    assert!(problems.is_empty(), "\n{}", problems.join("\n"));
}

/// Keys a scenario file needs that a README fragment leaves out.
const SCENARIO_FRAME: [(&str, &str); 3] = [
    ("name", "\"readme\""),
    ("duration_s", "30.0"),
    ("load_kg", "0.0"),
];

#[test]
fn every_toml_example_loads_as_what_it_is() {
    let mut seen = [0; 3];
    let mut problems = Vec::new();
    for (file, text) in readmes() {
        for b in split_blocks(&text).0.iter().filter(|b| b.lang == "toml") {
            let at = format!("{file}:{}", b.line);
            let has_key = |k: &str| b.text.lines().any(|l| l.starts_with(&format!("{k} =")));
            let outcome = if b.text.contains("[[fault]]") {
                seen[0] += 1;
                dynamixel::mock::script::FaultScript::parse(&b.text)
                    .map(drop)
                    .map_err(|e| e.to_string())
            } else if b.text.contains("[[disturbance]]") || has_key("name") || has_key("force_at_m")
            {
                seen[1] += 1;
                let frame: String = SCENARIO_FRAME
                    .iter()
                    .filter(|(k, _)| !has_key(k))
                    .map(|(k, v)| format!("{k} = {v}\n"))
                    .collect();
                Scenario::from_toml(&format!("{frame}{}", b.text))
                    .map_err(|e| e.to_string())
                    .and_then(|s| Setup::new(&s, None).map_err(|e| format!("{e:#}")))
                    .map(drop)
            } else {
                seen[2] += 1;
                Config::from_toml_str(&b.text, &at)
                    .map_err(|e| e.to_string())
                    .and_then(|c| {
                        CoreSettings::from_config(&c)
                            .map(drop)
                            .map_err(|e| e.to_string())
                    })
            };
            if let Err(e) = outcome {
                problems.push(format!("{at}: {e}"));
            }
        }
    }
    assert!(
        seen[0] >= 1 && seen[1] >= 3,
        "the READMEs' examples were not found: {seen:?} (faults, scenarios, configurations)"
    );
    assert!(problems.is_empty(), "\n{}", problems.join("\n"));
}

/// The configuration's tables, the first part of a dotted key the prose sets.
const SECTIONS: [&str; 7] = [
    "vehicle", "arm", "solver", "observer", "mavlink", "servos", "daemon",
];

#[test]
fn every_inline_configuration_setting_loads() {
    let mut problems = Vec::new();
    let mut checked = 0;
    for (file, text) in readmes() {
        for (line, span) in spans(&split_blocks(&text).1) {
            let Some((key, value)) = span.split_once(" = ") else {
                continue;
            };
            let section = key.split('.').next().unwrap_or("");
            if !key.contains('.') || !SECTIONS.contains(&section) || key.contains(' ') {
                continue;
            }
            checked += 1;
            let set = vec![format!("{key}={value}")];
            if let Err(e) =
                settings::apply(&Config::default(), &set, "the configuration", |t, o| {
                    Ok(Config::from_toml_str(t, o)?)
                })
            {
                problems.push(format!("{file}:{line}: `{span}`: {e:#}"));
            }
        }
    }
    assert!(checked >= 10, "only {checked} settings found");
    assert!(problems.is_empty(), "\n{}", problems.join("\n"));
}

/// Paths the README quotes from other projects' trees (PX4's), not this one's.
const OTHER_PROJECTS: [&str; 2] = [
    "src/modules/mavlink/mavlink_stream.cpp",
    "src/lib/mixer/MultirotorMixer/geometries/*.toml",
];

const TOP_DIRS: [&str; 7] = [
    "src/",
    "tests/",
    "benches/",
    "sitl/",
    "dynamixel/",
    "deploy/",
    ".cargo/",
];

#[test]
fn every_repository_path_the_prose_names_exists() {
    let mut problems = Vec::new();
    let mut checked = 0;
    for (file, text) in readmes() {
        for (line, span) in spans(&split_blocks(&text).1) {
            for word in span.split_whitespace() {
                let word = word
                    .trim_matches(['[', '('])
                    .trim_end_matches([',', '.', ')', ':', ';', ']']);
                if !TOP_DIRS.iter().any(|d| word.starts_with(d))
                    || OTHER_PROJECTS.contains(&word)
                    || is_placeholder(word)
                {
                    continue;
                }
                for path in expand_braces(word) {
                    checked += 1;
                    // `dir/*.toml`, `dir/name*.md`: the directory must exist.
                    let real = match path.find('*') {
                        Some(star) => path[..path[..star].rfind('/').unwrap_or(0)].to_string(),
                        None => path.clone(),
                    };
                    if !Path::new(&root().join(&real)).exists() {
                        problems.push(format!("{file}:{line}: `{path}` does not exist"));
                    }
                }
            }
        }
    }
    assert!(checked >= 50, "only {checked} paths found");
    assert!(problems.is_empty(), "\n{}", problems.join("\n"));
}

/// `sitl/src/autopilot/{paper,px4}.rs` as its two paths.
fn expand_braces(word: &str) -> Vec<String> {
    match (word.find('{'), word.find('}')) {
        (Some(open), Some(close)) if open < close => word[open + 1..close]
            .split(',')
            .map(|alt| format!("{}{alt}{}", &word[..open], &word[close + 1..]))
            .collect(),
        _ => vec![word.to_string()],
    }
}

#[test]
fn the_extraction_finds_what_it_is_shown() {
    let (blocks, prose) =
        split_blocks("a `aadc sim --out x`\n```sh\naadc run # c\n```\n``x `y` z``\n");
    assert_eq!(blocks.len(), 1);
    assert_eq!((blocks[0].lang.as_str(), blocks[0].line), ("sh", 3));
    assert_eq!(
        spans(&prose),
        vec![(1, "aadc sim --out x".into()), (5, "x `y` z".into())]
    );
    let cmds = commands_in(
        "nice -n 10 aadc sweep [--set 'a=[1]'] && sbatch --wrap 'aadc sweep merge --out c'",
        "t",
        true,
    );
    let args: Vec<Vec<String>> = cmds
        .iter()
        .map(|c| c.args.iter().map(|w| w.text.clone()).collect())
        .collect();
    assert_eq!(
        args,
        vec![
            vec!["sweep".to_string(), "--set".into(), "a=[1]".into()],
            vec!["sweep".into(), "merge".into(), "--out".into(), "c".into()],
        ]
    );
    for p in [
        "FILE",
        "K/N",
        "Q1,Q2,Q3,Q4",
        "NAME=VALUE",
        "FLIGHT.csv",
        "simN",
        "…",
    ] {
        assert!(is_placeholder(p), "{p}");
    }
    for v in [
        "AADC_ESO_W_R=12",
        "sim2",
        "deploy/quad-x.toml",
        "0.4",
        "px4",
    ] {
        assert!(!is_placeholder(v), "{v}");
    }
    // A flag that does not exist, and a value a flag does not take, are found.
    let bad = |line: &str| check_flags(&commands_in(line, "t", false).remove(0)).is_err();
    assert!(bad("aadc sim --scenario sim2 --no-such-flag"));
    assert!(bad("aadc sim --mode both"));
    assert!(!bad("aadc sim --mode compare|aadc [--controller px4]"));
}
