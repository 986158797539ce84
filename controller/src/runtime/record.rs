//! Recordings of a run: typed rows with named columns, pre-allocated so that rows are pushed in
//! the loop without allocating (rows beyond the capacity are counted and dropped), written as
//! CSV after the run and read back as the same rows.
//!
//! A recording's columns are defined once, by the row type ([`Record`], declared with
//! [`record!`](crate::record)): its fields in order are the CSV header, and reading a CSV back
//! finds every column by that name.

use std::io::Write;
use std::path::Path;

/// One value of a recording: stored as a number in the CSV.
pub trait Column: Copy {
    /// The value as written.
    fn to_f64(self) -> f64;
    /// The value read back.
    fn from_f64(v: f64) -> Self;
}

impl Column for f64 {
    fn to_f64(self) -> f64 {
        self
    }
    fn from_f64(v: f64) -> Self {
        v
    }
}

impl Column for u64 {
    fn to_f64(self) -> f64 {
        self as f64
    }
    fn from_f64(v: f64) -> Self {
        v as u64
    }
}

impl Column for u32 {
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
    fn from_f64(v: f64) -> Self {
        v as u32
    }
}

/// One row of a recording: a fixed list of named numeric columns.
pub trait Record: Copy {
    /// The column names, in CSV order.
    const COLUMNS: &'static [&'static str];
    /// Calls `out` with each value, in [`Record::COLUMNS`] order.
    fn for_each_value(&self, out: impl FnMut(f64));
    /// The row from its values in [`Record::COLUMNS`] order (`values.len()` is their number).
    fn from_values(values: &[f64]) -> Self;
}

/// Declares a row type of a recording: a `Copy` struct whose fields (each `f64`, `u64` or
/// `u32`) are the columns, in order, named as the fields.
#[macro_export]
macro_rules! record {
    (
        $(#[$meta:meta])*
        pub struct $name:ident {
            $( $(#[$fmeta:meta])* $field:ident : $ty:ty ),+ $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq)]
        pub struct $name {
            $( $(#[$fmeta])* pub $field: $ty ),+
        }

        impl $crate::runtime::record::Record for $name {
            const COLUMNS: &'static [&'static str] = &[$(stringify!($field)),+];

            fn for_each_value(&self, mut out: impl FnMut(f64)) {
                $( out($crate::runtime::record::Column::to_f64(self.$field)); )+
            }

            fn from_values(values: &[f64]) -> Self {
                let mut v = values.iter().copied();
                Self {
                    $( $field: $crate::runtime::record::Column::from_f64(
                        v.next().unwrap_or(f64::NAN),
                    ) ),+
                }
            }
        }
    };
}

/// A fixed-capacity recording of rows `R`.
#[derive(Clone, Debug)]
pub struct Recorder<R: Record> {
    rows: Vec<R>,
    dropped: u64,
}

impl<R: Record> Recorder<R> {
    /// Reserves `capacity` rows up front and touches every page of them, so that the resident
    /// memory does not grow while the recording fills (a soak checks that RSS stays flat).
    pub fn new(capacity: usize) -> Self {
        let blank = R::from_values(&[]);
        let mut rows = Vec::with_capacity(capacity);
        rows.resize(capacity, blank);
        rows.clear();
        Self { rows, dropped: 0 }
    }

    /// A recorder that keeps nothing (capacity 0).
    pub fn disabled() -> Self {
        Self::new(0)
    }

    /// Appends a row if there is room; never allocates. Returns the row's index when it was
    /// kept, for a later [`Recorder::row_mut`].
    #[inline]
    pub fn push(&mut self, row: R) -> Option<usize> {
        if self.rows.len() < self.rows.capacity() {
            self.rows.push(row);
            Some(self.rows.len() - 1)
        } else {
            self.dropped += 1;
            None
        }
    }

    /// The kept row `index`, to fill in a value known only after it was pushed (a plant's
    /// round trip, when the state's command arrives).
    #[inline]
    pub fn row_mut(&mut self, index: usize) -> Option<&mut R> {
        self.rows.get_mut(index)
    }

    /// Rows kept.
    pub fn rows(&self) -> &[R] {
        &self.rows
    }

    /// Rows dropped for lack of room.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Writes the header and the rows as CSV.
    pub fn write_csv(&self, path: &Path) -> std::io::Result<()> {
        let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
        writeln!(w, "{}", R::COLUMNS.join(","))?;
        for row in &self.rows {
            let mut result = Ok(());
            let mut first = true;
            row.for_each_value(|v| {
                if result.is_ok() {
                    let sep = if first { "" } else { "," };
                    result = write!(w, "{sep}{v}");
                }
                first = false;
            });
            result?;
            w.write_all(b"\n")?;
        }
        w.flush()
    }
}

/// Reads a CSV written by [`Recorder::write_csv`] (or by another program with the same
/// columns) as rows `R`: every column of `R` is found by its name in the header, in any order,
/// so that a file with more columns reads too. A missing column or a value that is not a
/// number is an error naming the file.
pub fn read_records<R: Record>(path: &Path) -> std::io::Result<Vec<R>> {
    let invalid = |msg: String| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("{}: {msg}", path.display()),
        )
    };
    let text = std::fs::read_to_string(path)?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let positions = R::COLUMNS
        .iter()
        .map(|name| {
            header
                .iter()
                .position(|h| h == name)
                .ok_or_else(|| invalid(format!("the recording has no column {name}")))
        })
        .collect::<std::io::Result<Vec<usize>>>()?;
    let mut rows = Vec::new();
    let mut line_values = Vec::with_capacity(header.len());
    let mut values = vec![0.0; positions.len()];
    for (i, line) in lines.enumerate() {
        line_values.clear();
        for field in line.split(',') {
            let v = field
                .parse::<f64>()
                .map_err(|e| invalid(format!("line {}: {e}", i + 2)))?;
            line_values.push(v);
        }
        for (value, &p) in values.iter_mut().zip(&positions) {
            *value = *line_values
                .get(p)
                .ok_or_else(|| invalid(format!("line {}: too few values", i + 2)))?;
        }
        rows.push(R::from_values(&values));
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    crate::record! {
        /// A test row.
        pub struct Sample {
            /// Time.
            t: f64,
            /// A count.
            n: u64,
            /// An id.
            id: u32,
        }
    }

    crate::record! {
        /// The same recording seen through fewer columns, in another order.
        pub struct Part {
            /// An id.
            id: u32,
            /// Time.
            t: f64,
        }
    }

    #[test]
    fn keeps_capacity_rows_and_round_trips() {
        assert_eq!(Sample::COLUMNS, &["t", "n", "id"]);
        let mut r = Recorder::<Sample>::new(2);
        r.push(Sample {
            t: 0.0,
            n: 3,
            id: 7,
        });
        r.push(Sample {
            t: 0.1,
            n: 4,
            id: 7,
        });
        r.push(Sample {
            t: 0.2,
            n: 5,
            id: 7,
        });
        assert_eq!(r.rows().len(), 2);
        assert_eq!(r.dropped(), 1);
        let path = std::env::temp_dir().join(format!("recorder-{}.csv", std::process::id()));
        r.write_csv(&path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text, "t,n,id\n0,3,7\n0.1,4,7\n");
        assert_eq!(read_records::<Sample>(&path).unwrap(), r.rows());
        let part = read_records::<Part>(&path).unwrap();
        assert_eq!(part[1], Part { id: 7, t: 0.1 });
        std::fs::write(&path, "t,id\n0,7\n").unwrap();
        let missing = read_records::<Sample>(&path).unwrap_err();
        assert!(missing.to_string().contains("no column n"), "{missing}");
        std::fs::write(&path, "t,n,id\n0,x,7\n").unwrap();
        assert!(read_records::<Sample>(&path).is_err());
        std::fs::remove_file(&path).ok();
    }
}
