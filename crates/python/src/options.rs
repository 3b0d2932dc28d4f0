//! Keyword arguments parsed by the command line's own `Args` (one definition of every option's
//! name, default and check): `median_size=5` is `--median-size 5`, `no_fill_holes=True` is
//! `--no-fill-holes`, `False`/`None` leave an option at its default, a list is
//! comma-separated (`voxel_size=(1e-5, 2e-5, 2e-5)` style options).

use crate::errors::{param, Result};
use clap::{Args, FromArgMatches};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyList, PyTuple};

/// `A` from `fixed` command-line words (placeholders for the positionals the Python call
/// replaces by arrays) and the keywords, refusing the keywords in `refused` (the CLI's file
/// handling, which the Python call does not have) with a pointer to what replaces them.
pub fn parse<A: Args + FromArgMatches>(
    command: &str,
    fixed: &[&str],
    kwargs: &[(String, Bound<'_, PyAny>)],
    refused: &[(&str, &str)],
) -> Result<A> {
    let mut argv: Vec<String> = fixed.iter().map(|s| s.to_string()).collect();
    for (k, v) in kwargs {
        if let Some((_, why)) = refused.iter().find(|(r, _)| r == k) {
            return Err(param(format!(
                "`{k}` is not an option of grainbreak.{command}: {why}"
            )));
        }
        let flag = format!("--{}", k.replace('_', "-"));
        if v.is_none() {
            continue;
        }
        if v.is_instance_of::<PyBool>() {
            if v.extract::<bool>()? {
                argv.push(flag);
            }
            continue;
        }
        let words: Vec<String> = if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
            let items: Vec<String> = v
                .try_iter()?
                .map(|x| x.and_then(|x| Ok(x.str()?.to_string())))
                .collect::<PyResult<_>>()?;
            vec![items.join(",")]
        } else {
            vec![v.str()?.to_string()]
        };
        // `--flag=value`: a value starting with '-' (a negative number) stays a value.
        for w in words {
            argv.push(format!("{flag}={w}"));
        }
    }
    let cmd = A::augment_args(clap::Command::new("grainbreak").no_binary_name(true));
    let m = cmd
        .try_get_matches_from(&argv)
        .map_err(|e| clap_error(command, e))?;
    A::from_arg_matches(&m).map_err(|e| clap_error(command, e))
}

/// Clap's message (the error and its tips), with every `--option` written as the Python
/// keyword it came from.
fn clap_error(command: &str, e: clap::Error) -> crate::errors::Failure {
    let text = e.render().to_string();
    let lines: Vec<&str> = text
        .lines()
        .map(str::trim)
        .filter(|l| l.starts_with("error:") || l.starts_with("tip:"))
        .map(|l| l.trim_start_matches("error: "))
        .collect();
    param(format!(
        "grainbreak.{command}: {} (help(grainbreak.{command}) lists the keywords)",
        as_keywords(&lines.join("; "))
    ))
}

/// `--median-size` -> `median_size` wherever it appears in `s`.
fn as_keywords(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut rest = s;
    while let Some(i) = rest.find("--") {
        out.push_str(&rest[..i]);
        let tail = &rest[i + 2..];
        let n = tail
            .find(|c: char| !(c.is_ascii_alphanumeric() || c == '-'))
            .unwrap_or(tail.len());
        if n == 0 {
            out.push_str("--");
        } else {
            out.push_str(&tail[..n].replace('-', "_"));
        }
        rest = &tail[n..];
    }
    out.push_str(rest);
    out.replace("unexpected argument", "unknown keyword")
}

/// The keywords of `A` (skipping positionals and `refused`), each with its default and help,
/// for the Python docstring: the same text as `grainbreak COMMAND --help`.
pub fn help<A: Args>(refused: &[(&str, &str)]) -> String {
    let cmd = A::augment_args(clap::Command::new("x"));
    let mut out = String::new();
    for a in cmd.get_arguments() {
        let Some(long) = a.get_long() else { continue };
        let key = long.replace('-', "_");
        if refused.iter().any(|(r, _)| *r == key) || key == "help" {
            continue;
        }
        let default: Vec<String> = a
            .get_default_values()
            .iter()
            .map(|v| v.to_string_lossy().to_string())
            .collect();
        let takes_value = a.get_num_args().map(|n| n.takes_values()).unwrap_or(true)
            && !matches!(a.get_action(), clap::ArgAction::SetTrue);
        let kind = if !takes_value {
            " (flag: True/False)".to_string()
        } else if default.is_empty() {
            String::new()
        } else {
            format!(" = {}", default.join(","))
        };
        let possible: Vec<String> = a
            .get_possible_values()
            .iter()
            .map(|p| p.get_name().to_string())
            .collect();
        let help = a
            .get_long_help()
            .or(a.get_help())
            .map(|h| h.to_string())
            .unwrap_or_default();
        out.push_str(&format!("{key}{kind}\n"));
        for line in help.lines() {
            out.push_str(&format!("    {line}\n"));
        }
        if !possible.is_empty() {
            out.push_str(&format!("    one of: {}\n", possible.join(", ")));
        }
    }
    out
}

/// Keyword arguments as (name, value) pairs in call order.
pub fn pairs<'py>(
    kwargs: Option<&Bound<'py, PyDict>>,
) -> PyResult<Vec<(String, Bound<'py, PyAny>)>> {
    let mut v = Vec::new();
    if let Some(d) = kwargs {
        for (k, val) in d.iter() {
            v.push((k.extract::<String>()?, val));
        }
    }
    Ok(v)
}
