//! Pre-allocated run recordings: rows are pushed in the loop without allocating (rows beyond
//! the capacity are counted and dropped) and written as CSV after the run.

use std::io::Write;
use std::path::Path;

/// A fixed-capacity table of `N` columns.
#[derive(Clone, Debug)]
pub struct Recorder<const N: usize> {
    header: [&'static str; N],
    rows: Vec<[f64; N]>,
    dropped: u64,
}

impl<const N: usize> Recorder<N> {
    /// Reserves `capacity` rows up front and touches every page of them, so that the resident
    /// memory does not grow while the recording fills (a soak checks that RSS stays flat).
    pub fn new(header: [&'static str; N], capacity: usize) -> Self {
        let mut rows = Vec::with_capacity(capacity);
        rows.resize(capacity, [f64::NAN; N]);
        rows.clear();
        Self {
            header,
            rows,
            dropped: 0,
        }
    }

    /// A recorder that keeps nothing (capacity 0).
    pub fn disabled(header: [&'static str; N]) -> Self {
        Self::new(header, 0)
    }

    /// Appends a row if there is room; never allocates.
    #[inline]
    pub fn push(&mut self, row: [f64; N]) {
        if self.rows.len() < self.rows.capacity() {
            self.rows.push(row);
        } else {
            self.dropped += 1;
        }
    }

    /// Rows kept.
    pub fn rows(&self) -> &[[f64; N]] {
        &self.rows
    }

    /// Rows dropped for lack of room.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Writes the header and the rows as CSV.
    pub fn write_csv(&self, path: &Path) -> std::io::Result<()> {
        let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
        writeln!(w, "{}", self.header.join(","))?;
        for row in &self.rows {
            let mut first = true;
            for v in row {
                if !first {
                    w.write_all(b",")?;
                }
                write!(w, "{v}")?;
                first = false;
            }
            w.write_all(b"\n")?;
        }
        w.flush()
    }
}

/// Reads a CSV written by [`Recorder::write_csv`]: the header and the rows.
pub fn read_csv(path: &Path) -> std::io::Result<(Vec<String>, Vec<Vec<f64>>)> {
    let text = std::fs::read_to_string(path)?;
    let mut lines = text.lines();
    let header = lines
        .next()
        .unwrap_or("")
        .split(',')
        .map(str::to_string)
        .collect();
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let row: Result<Vec<f64>, _> = line.split(',').map(str::parse::<f64>).collect();
        rows.push(row.map_err(|e| {
            std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("{}: line {}: {e}", path.display(), i + 2),
            )
        })?);
    }
    Ok((header, rows))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_capacity_rows_and_round_trips() {
        let mut r = Recorder::new(["t", "x"], 2);
        r.push([0.0, 1.5]);
        r.push([0.1, -2.0]);
        r.push([0.2, 3.0]);
        assert_eq!(r.rows().len(), 2);
        assert_eq!(r.dropped(), 1);
        let path = std::env::temp_dir().join(format!("recorder-{}.csv", std::process::id()));
        r.write_csv(&path).unwrap();
        let (h, rows) = read_csv(&path).unwrap();
        std::fs::remove_file(&path).ok();
        assert_eq!(h, vec!["t", "x"]);
        assert_eq!(rows, vec![vec![0.0, 1.5], vec![0.1, -2.0]]);
    }
}
