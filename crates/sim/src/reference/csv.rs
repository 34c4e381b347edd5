//! The comma-separated tables that the project reads (a reference path, a robot's log for
//! `kmpc import`), with one set of rules:
//!
//! - blank lines and lines starting with `#` are skipped (they still count for line numbers);
//! - the first other line is the header: names separated by commas, trimmed; a column is
//!   found by its name (any order, other columns allowed);
//! - every row has as many fields as the header, each a finite number;
//! - an error names the 1-based line of the file.
use std::fmt;

/// A malformed table: the line (1-based, as an editor numbers it) and what is wrong.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CsvError {
    /// 1-based line of the file (0 for the file as a whole).
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for CsvError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line == 0 {
            f.write_str(&self.message)
        } else {
            write!(f, "line {}: {}", self.line, self.message)
        }
    }
}

impl std::error::Error for CsvError {}

/// A table: its header and its rows, each with its line number.
#[derive(Debug, Clone, PartialEq)]
pub struct CsvTable<'a> {
    /// The column names, trimmed.
    pub header: Vec<&'a str>,
    /// Line of the header (1-based).
    pub header_line: usize,
    /// The rows: line (1-based) and fields (trimmed), as many as the header's.
    pub rows: Vec<(usize, Vec<&'a str>)>,
}

impl<'a> CsvTable<'a> {
    /// Splits `text` into a header and rows (module rules); a row with another number of
    /// fields than the header is an error. An empty table (no header) is an error.
    pub fn parse(text: &'a str) -> Result<Self, CsvError> {
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim()))
            .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
        let Some((header_line, header)) = lines.next() else {
            return Err(CsvError {
                line: 0,
                message: "no header (the file has no line that is not blank or a comment)".into(),
            });
        };
        let header: Vec<&str> = header.split(',').map(str::trim).collect();
        let mut rows = Vec::new();
        for (line, l) in lines {
            let fields: Vec<&str> = l.split(',').map(str::trim).collect();
            if fields.len() != header.len() {
                return Err(CsvError {
                    line,
                    message: format!("{} fields, the header has {}", fields.len(), header.len()),
                });
            }
            rows.push((line, fields));
        }
        Ok(Self {
            header,
            header_line,
            rows,
        })
    }

    /// True when every field of the header parses as a number: a file without a header.
    pub fn header_is_numeric(&self) -> bool {
        self.header.iter().all(|h| h.parse::<f64>().is_ok())
    }

    /// The index of the first column called one of `names` (the first name is the one the
    /// error gives).
    pub fn column(&self, names: &[&str]) -> Result<usize, CsvError> {
        self.header
            .iter()
            .position(|h| names.contains(h))
            .ok_or_else(|| CsvError {
                line: self.header_line,
                message: format!(
                    "no column `{}` in the header `{}`",
                    names[0],
                    self.header.join(",")
                ),
            })
    }

    /// Field `column` of the row at `line`, as a finite number.
    pub fn number(&self, line: usize, fields: &[&str], column: usize) -> Result<f64, CsvError> {
        let field = fields[column];
        let name = self.header[column];
        match field.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(_) => Err(CsvError {
                line,
                message: format!("non-finite `{field}` in column `{name}`"),
            }),
            Err(_) => Err(CsvError {
                line,
                message: format!("`{field}` in column `{name}` is not a number"),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_header_names_the_columns_and_lines_are_the_file_s() {
        let t = CsvTable::parse("# a comment\n\nY, t ,X\n1,0,2\n\n3,1,4\n").unwrap();
        assert_eq!(t.header, ["Y", "t", "X"]);
        assert_eq!(t.header_line, 3);
        assert_eq!(t.rows.len(), 2);
        assert_eq!(t.rows[1].0, 6);
        assert_eq!(t.column(&["X", "x"]).unwrap(), 2);
        assert_eq!(t.column(&["t"]).unwrap(), 1);
        let (line, fields) = &t.rows[0];
        assert_eq!(t.number(*line, fields, 0).unwrap(), 1.0);
        assert!(!t.header_is_numeric());
    }

    #[test]
    fn errors_name_the_line_the_column_and_the_field() {
        let e = CsvTable::parse("t,X,Y\n0,0,0\n1,2\n").unwrap_err();
        assert_eq!(e.to_string(), "line 3: 2 fields, the header has 3");
        let t = CsvTable::parse("t,X,Y\n0,0,0\n1,abc,0\n2,inf,0\n").unwrap();
        let (line, f) = &t.rows[1];
        assert_eq!(
            t.number(*line, f, 1).unwrap_err().to_string(),
            "line 3: `abc` in column `X` is not a number"
        );
        let (line, f) = &t.rows[2];
        assert_eq!(
            t.number(*line, f, 1).unwrap_err().to_string(),
            "line 4: non-finite `inf` in column `X`"
        );
        assert_eq!(
            t.column(&["theta", "θ"]).unwrap_err().to_string(),
            "line 1: no column `theta` in the header `t,X,Y`"
        );
        assert_eq!(
            CsvTable::parse("# only\n\n").unwrap_err().to_string(),
            "no header (the file has no line that is not blank or a comment)"
        );
    }
}
