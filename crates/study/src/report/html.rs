//! HTML pieces of the report: escaping, rich text, number formats, table rows, the inline
//! style sheet and script.

use super::Range3;
use std::fmt::Write as _;

/// HTML-escapes text (element content and attribute values).
pub fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            _ => o.push(c),
        }
    }
    o
}

/// HTML-escapes report text and writes its subscripts as `<sub>`: the figures' `_{x}`
/// markers, `_x` where it joins a one-letter symbol to a one-character subscript (F_D, σ_f,
/// P_s, F_f: the character before `_` is a letter starting a word and the one after ends
/// it), and the Unicode subscript digits (σ₀). Words with underscores (CSV column names such
/// as sigma_f_mpa or d_mm, relation names such as fd_vs_d_before) are kept as they are, so it
/// is safe on captions that name columns. For text the report controls (captions, titles,
/// headings), never for data such as error messages.
pub fn rich_html(s: &str) -> String {
    let c: Vec<char> = s.chars().collect();
    let word = |i: usize| {
        c.get(i)
            .is_some_and(|ch| ch.is_alphanumeric() || *ch == '_')
    };
    let mut o = String::with_capacity(s.len() + 16);
    let mut i = 0;
    while i < c.len() {
        let ch = c[i];
        if ch == '_' && c.get(i + 1) == Some(&'{') {
            if let Some(j) = c[i + 2..].iter().position(|&x| x == '}') {
                let inner: String = c[i + 2..i + 2 + j].iter().collect();
                let _ = write!(o, "<sub>{}</sub>", escape(&inner));
                i += j + 3;
                continue;
            }
        }
        if ch == '_'
            && i > 0
            && c[i - 1].is_alphabetic()
            && (i < 2 || !word(i - 2))
            && c.get(i + 1).is_some_and(|x| x.is_alphanumeric())
            && !word(i + 2)
        {
            let _ = write!(o, "<sub>{}</sub>", escape(&c[i + 1].to_string()));
            i += 2;
            continue;
        }
        match ch {
            '₀'..='₉' => {
                let d = (ch as u32 - '₀' as u32) as u8;
                let _ = write!(o, "<sub>{d}</sub>");
            }
            _ => o.push_str(&escape(&ch.to_string())),
        }
        i += 1;
    }
    o
}

pub(super) fn f(v: f64, decimals: usize) -> String {
    if v.is_finite() {
        format!("{v:.decimals$}")
    } else {
        "n/a".into()
    }
}

/// Significant-digit format for MSE and parameters, whose magnitudes vary widely.
pub(super) fn g(v: f64) -> String {
    if !v.is_finite() {
        return "n/a".into();
    }
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        format!("{v:.4e}")
    } else {
        format!("{v:.5}")
    }
}

pub(super) fn ci(c: [f64; 2], d: usize) -> String {
    if c.iter().all(|x| x.is_finite()) {
        format!("[{}, {}]", f(c[0], d), f(c[1], d))
    } else {
        "n/a".into()
    }
}

/// The paper's figure number encoded in a figure id (`fig09b_...` -> "9b"), if any.
pub(super) fn paper_figure(id: &str) -> Option<String> {
    let rest = id.strip_prefix("fig")?;
    let code = rest.split('_').next()?;
    let digits: String = code.chars().take_while(|c| c.is_ascii_digit()).collect();
    let n: u32 = digits.parse().ok()?;
    Some(format!("{n}{}", &code[digits.len()..]))
}

/// A row of the summary table: `th` is report text (escaped, subscripts as `<sub>`), `td`
/// ready HTML.
pub(super) fn row(h: &mut String, th: &str, td: &str) {
    let _ = writeln!(h, "<tr><th>{}</th><td>{}</td></tr>", rich_html(th), td);
}

pub(super) fn range_text(r: &Option<Range3>, d: usize, unit: &str) -> String {
    match r {
        Some(r) => format!(
            "{} – {} (mean {}){}{unit}, n = {}",
            f(r.min, d),
            f(r.max, d),
            f(r.mean, d),
            if unit.is_empty() { "" } else { " " },
            r.n
        ),
        None => "n/a".into(),
    }
}

pub(super) const STYLE: &str = "body{font-family:'DejaVu Sans',Helvetica,Arial,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222;line-height:1.45}\
h1{font-size:1.7em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}\
table{border-collapse:collapse;margin:.6em 0 1.2em}th,td{border:1px solid #ccc;padding:.25em .6em;text-align:left;vertical-align:top}\
th{background:#f3f3f3;font-weight:600}td.num{text-align:right;font-variant-numeric:tabular-nums}\
tr.warn td,td.warn{background:#fde2dc}figure{margin:1.5em 0;page-break-inside:avoid}\
figure img{width:100%;height:auto;border:1px solid #ddd}figcaption{font-size:.92em;margin-top:.4em}\
pre{background:#f7f7f7;border:1px solid #ddd;padding:.8em;overflow-x:auto;font-size:.85em}\
.note{color:#555;font-size:.92em}";

/// After load, puts the number of decoded images into the title, which headless checks (and
/// a curious reader) can read without a DevTools connection.
pub(super) const SCRIPT: &str =
    "window.addEventListener('load',function(){var im=document.images,ok=0;\
for(var i=0;i<im.length;i++){if(im[i].complete&&im[i].naturalWidth>0){ok++;}}\
document.title='grainbreak study report \u{2014} images decoded: '+ok+' of '+im.length;});";
