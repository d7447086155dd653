//! The results document (`docs/results.md`): each evaluation writes its own section, headed by
//! the command, the machine and the time it took, replacing the section of the same title.

use std::path::Path;

use anyhow::Context;

/// A section: its `## title`, the command, machine and minutes that made it, and its body, whose
/// own headings become `###` (so that the document's sections stay its `##` ones).
pub fn section(title: &str, command: &str, minutes: f64, body: &str) -> String {
    let body: Vec<String> = body
        .trim_end()
        .lines()
        .map(|l| match l.trim_start_matches('#') {
            rest if rest.len() < l.len() => format!("###{rest}"),
            _ => l.to_owned(),
        })
        .collect();
    format!(
        "## {title}\n\n`{command}` — {}, {minutes:.1} min.\n\n{}\n",
        ugrasp_bench::Machine::here().describe(),
        body.join("\n")
    )
}

/// Writes `section` (made by [`section`]) into the markdown file `file`: in place of the section
/// with the same `## ` heading where there is one, else at the end. A new file gets a title.
pub fn write_section(file: &Path, section: &str) -> anyhow::Result<()> {
    let heading = section.lines().next().context("an empty section")?;
    let old = match std::fs::read_to_string(file) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => "# Results\n".to_owned(),
        Err(e) => return Err(anyhow::anyhow!("{}: {e}", file.display())),
    };
    let lines: Vec<&str> = old.lines().collect();
    let start = lines.iter().position(|l| *l == heading);
    let text = match start {
        Some(i) => {
            let end = lines[i + 1..].iter().position(|l| l.starts_with("## ")).map_or(lines.len(), |j| i + 1 + j);
            let mut out = lines[..i].join("\n");
            out.push('\n');
            out.push_str(section.trim_end());
            out.push('\n');
            if end < lines.len() {
                out.push('\n');
                out.push_str(&lines[end..].join("\n"));
                out.push('\n');
            }
            out
        }
        None => format!("{}\n\n{}\n", old.trim_end(), section.trim_end()),
    };
    std::fs::write(file, text).with_context(|| format!("{}: cannot write", file.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_section_replaces_its_namesake_and_leaves_the_others() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("results.md");
        write_section(&file, &section("A", "ugrasp eval --a", 1.0, "first a")).unwrap();
        write_section(&file, &section("B", "ugrasp eval --b", 2.0, "first b")).unwrap();
        write_section(&file, &section("A", "ugrasp eval --a", 3.0, "# Report\n\nsecond a\n\n## Table")).unwrap();
        let text = std::fs::read_to_string(&file).unwrap();
        assert!(text.starts_with("# Results\n"), "{text}");
        assert_eq!(text.matches("## A").count(), 1, "{text}");
        assert!(text.contains("second a") && !text.contains("first a"), "{text}");
        assert!(text.find("## A").unwrap() < text.find("## B").unwrap(), "order kept: {text}");
        assert!(text.contains("first b") && text.contains("`ugrasp eval --b` — "), "{text}");
        assert!(text.contains("3.0 min"), "{text}");
        // The body's own headings sit under the section's.
        assert!(text.contains("### Report") && text.contains("### Table"), "{text}");
    }
}
