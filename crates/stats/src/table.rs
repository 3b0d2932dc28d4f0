//! A small CSV table reader with error messages that name the file, line and column.
//!
//! Every reader of this crate (strength tables, regression data, lab curves) goes through
//! [`Table`], so that a non-numeric cell is reported the same way everywhere. Lines starting
//! with `#` are comments; cells are trimmed; rows must all have the header's length.

use std::path::Path;

use crate::error::{Result, StatsError};

/// A CSV file held as text cells, with the data line number of every row.
#[derive(Clone, Debug)]
pub struct Table {
    /// Name used in error messages (the file path, or what the caller passed).
    pub source_name: String,
    /// Header cells, trimmed.
    pub headers: Vec<String>,
    /// Data rows, trimmed cells.
    pub rows: Vec<Vec<String>>,
    /// 1-based line number in the file of each row (for messages).
    pub lines: Vec<u64>,
}

impl Table {
    /// Reads a CSV file with a header row.
    pub fn read(path: &Path) -> Result<Table> {
        let file = std::fs::File::open(path).map_err(|source| StatsError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Table::from_reader(file, &path.display().to_string())
    }

    /// Parses CSV text from any reader; `source_name` is used in error messages.
    pub fn from_reader<R: std::io::Read>(reader: R, source_name: &str) -> Result<Table> {
        let csv_err = |e: csv::Error| StatsError::Csv {
            source_name: source_name.to_string(),
            detail: e.to_string(),
        };
        let mut rdr = csv::ReaderBuilder::new()
            .has_headers(true)
            .comment(Some(b'#'))
            .trim(csv::Trim::All)
            .from_reader(reader);
        let headers: Vec<String> = rdr
            .headers()
            .map_err(csv_err)?
            .iter()
            .map(str::to_string)
            .collect();
        if headers.iter().all(|h| h.is_empty()) {
            return Err(StatsError::Csv {
                source_name: source_name.to_string(),
                detail: "empty file or empty header row".to_string(),
            });
        }
        // Columns are looked up by name (case-insensitive): with two of the same name the first
        // would be read silently, and which one the user meant is unknowable.
        for (i, h) in headers.iter().enumerate() {
            if !h.is_empty() && headers[..i].iter().any(|g| g.eq_ignore_ascii_case(h)) {
                return Err(StatsError::Csv {
                    source_name: source_name.to_string(),
                    detail: format!("column `{h}` appears twice in the header row"),
                });
            }
        }
        let mut rows = Vec::new();
        let mut lines = Vec::new();
        for rec in rdr.records() {
            let rec = rec.map_err(csv_err)?;
            // A blank line in the middle of a table is skipped by the csv crate already;
            // a row of only empty cells ("" , "") is treated the same way.
            if rec.iter().all(str::is_empty) {
                continue;
            }
            lines.push(rec.position().map_or(0, |p| p.line()));
            rows.push(rec.iter().map(str::to_string).collect());
        }
        Ok(Table {
            source_name: source_name.to_string(),
            headers,
            rows,
            lines,
        })
    }

    /// Index of the column called `name` (case-insensitive).
    pub fn column_index(&self, name: &str) -> Option<usize> {
        let name = name.trim();
        self.headers
            .iter()
            .position(|h| h.eq_ignore_ascii_case(name))
    }

    fn missing(&self, name: &str) -> StatsError {
        StatsError::MissingColumn {
            source_name: self.source_name.clone(),
            column: name.to_string(),
            available: self.headers.join(", "),
        }
    }

    /// The column called `name` parsed as numbers. Empty or non-numeric cells, and
    /// `nan`/`inf` spellings, are errors naming the line: a silently dropped cell would
    /// change a statistic without anyone noticing.
    pub fn numeric_column(&self, name: &str) -> Result<Vec<f64>> {
        let idx = self.column_index(name).ok_or_else(|| self.missing(name))?;
        self.numeric_column_at(idx)
    }

    /// Like [`Table::numeric_column`], by column index.
    pub fn numeric_column_at(&self, idx: usize) -> Result<Vec<f64>> {
        self.rows
            .iter()
            .zip(&self.lines)
            .map(|(row, &line)| {
                let cell = &row[idx];
                parse_number(cell).ok_or_else(|| StatsError::NonNumeric {
                    source_name: self.source_name.clone(),
                    column: self.headers[idx].clone(),
                    line,
                    value: cell.clone(),
                })
            })
            .collect()
    }

    /// The column called `name` as text.
    pub fn text_column(&self, name: &str) -> Result<Vec<String>> {
        let idx = self.column_index(name).ok_or_else(|| self.missing(name))?;
        Ok(self.rows.iter().map(|r| r[idx].clone()).collect())
    }

    /// Index of the first column whose first data cell is a number: the "default column"
    /// of the CLI. Only the first cell decides, so that a typo further down is reported as
    /// an error rather than making the reader silently pick another column.
    pub fn first_numeric_column(&self) -> Option<usize> {
        let first = self.rows.first()?;
        first.iter().position(|c| parse_number(c).is_some())
    }
}

/// Parses a finite number; anything else (empty, text, NaN, inf) is `None`.
fn parse_number(cell: &str) -> Option<f64> {
    cell.parse::<f64>().ok().filter(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_and_reports_lines() {
        let text = "# comment\nid, strength_mpa\na, 1.5\nb, x\n";
        let t = Table::from_reader(text.as_bytes(), "t.csv").unwrap();
        assert_eq!(t.headers, vec!["id", "strength_mpa"]);
        assert_eq!(t.first_numeric_column(), Some(1));
        match t.numeric_column("Strength_MPa").unwrap_err() {
            StatsError::NonNumeric { line, value, .. } => {
                assert_eq!(line, 4);
                assert_eq!(value, "x");
            }
            e => panic!("wrong error {e}"),
        }
        assert!(matches!(
            t.numeric_column("force_n"),
            Err(StatsError::MissingColumn { .. })
        ));
    }

    #[test]
    fn duplicated_column_names_are_an_error() {
        let e = Table::from_reader("x,y,X\n1,2,3\n".as_bytes(), "d.csv").unwrap_err();
        assert!(e.to_string().contains("`X` appears twice"), "{e}");
        assert!(Table::from_reader("x,y\n1,2\n".as_bytes(), "d.csv").is_ok());
    }

    #[test]
    fn rejects_nan_and_ragged_rows() {
        let t = Table::from_reader("v\n1\nNaN\n".as_bytes(), "t").unwrap();
        assert!(t.numeric_column("v").is_err());
        assert!(Table::from_reader("a,b\n1,2\n3\n".as_bytes(), "t").is_err());
        assert!(Table::from_reader("".as_bytes(), "t").is_err());
    }
}
