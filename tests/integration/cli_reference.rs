//! `docs/cli.md`, the command-line reference, is what the binaries' clap definitions generate
//! (`help-markdown`, a hidden subcommand of each): a help string changed without regenerating
//! the reference fails here. `scripts/cli-reference.sh` regenerates it.

use crate::common::{TestCommand, workspace_root};

/// The binaries the reference documents, in its order.
const BINARIES: [&str; 2] = ["softspin-record", "softspin"];

/// The reference as the binaries generate it now.
fn generated() -> String {
    let mut doc = String::from(
        "# Command-line reference\n\n\
         Generated from the binaries' own help (`scripts/cli-reference.sh`); do not edit by hand. \
         `BINARY --help` and `BINARY SUBCOMMAND --help` print the same text.\n\n",
    );
    for name in BINARIES {
        let out = TestCommand::new(name).arg("help-markdown").assert_ok();
        let text = String::from_utf8(out.stdout).expect("the reference is UTF-8");
        // One level down: each binary's title under the page's.
        for line in text.lines() {
            if line.starts_with('#') {
                doc.push('#');
            }
            doc.push_str(line);
            doc.push('\n');
        }
        doc.push('\n');
    }
    doc.truncate(doc.trim_end().len());
    doc.push('\n');
    doc
}

#[test]
fn the_committed_cli_reference_is_what_the_binaries_generate() {
    let path = workspace_root().join("docs/cli.md");
    let now = generated();
    if std::env::var_os("SOFTSPIN_WRITE_CLI_REFERENCE").is_some() {
        std::fs::write(&path, &now).unwrap();
        return;
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    if committed != now {
        let first = committed
            .lines()
            .zip(now.lines())
            .position(|(a, b)| a != b)
            .unwrap_or(committed.lines().count().min(now.lines().count()));
        panic!(
            "docs/cli.md differs from what the binaries generate (first at line {}: committed \
             {:?}, generated {:?}); run scripts/cli-reference.sh and commit docs/cli.md",
            first + 1,
            committed.lines().nth(first).unwrap_or("<end>"),
            now.lines().nth(first).unwrap_or("<end>")
        );
    }
}

#[test]
fn every_subcommand_is_in_the_reference_and_help_markdown_is_not() {
    let reference = generated();
    for (name, subcommands) in [
        (
            "softspin-record",
            &[
                "run",
                "init-plan",
                "doctor",
                "stop",
                "hand",
                "emulate-hand",
                "emulate-arm",
                "contact-sheet",
            ][..],
        ),
        (
            "softspin",
            &[
                "report", "table1", "eval", "campaign", "optimize", "segment", "score", "merge",
                "viz", "inspect", "convert",
            ][..],
        ),
    ] {
        for sub in subcommands {
            assert!(
                reference.contains(&format!("## `{name} {sub}`")),
                "{name} {sub} is missing from the reference"
            );
        }
    }
    assert!(
        !reference.contains("help-markdown"),
        "the hidden subcommand is documented"
    );
}
