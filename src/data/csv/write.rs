//! Datasets out as CSV, losslessly.

use super::ChannelKind;
use crate::data::{Dataset, TimeBase};
use crate::signal::Signals;
use rayon::prelude::*;
use std::io::{self, Write};
use std::ops::Range;

/// Writes `k,r1..,u1..,y1..,ym1..` (the `ym` columns only when the dataset has them; `t`
/// instead of `k` for times, timestamps in RFC 3339 UTC; missing samples as empty cells).
pub fn write_csv<W: Write>(dataset: &Dataset, out: W) -> io::Result<()> {
    let mut out = io::BufWriter::with_capacity(1 << 16, out);
    let groups: Vec<(ChannelKind, &Signals)> = [
        (ChannelKind::R, Some(&dataset.r)),
        (ChannelKind::U, Some(&dataset.u)),
        (ChannelKind::Y, Some(&dataset.y)),
        (ChannelKind::Ym, dataset.ym.as_ref()),
    ]
    .into_iter()
    .filter_map(|(kind, signals)| signals.map(|s| (kind, s)))
    .collect();
    let kinds = groups.iter().flat_map(|(kind, s)| std::iter::repeat_n(*kind, s.n_channels()));
    out.write_all(&csv_header(dataset.time_base, kinds))?;
    let columns: Vec<&[f64]> = groups.iter().flat_map(|(_, s)| s.channels()).map(Vec::as_slice).collect();
    // Formatting the numbers is most of the writer's time, and rows format independently:
    // blocks of rows are formatted on the pool, a few blocks per thread at a time so that the
    // text held stays small, and written in order.
    let n = dataset.n_samples();
    let blocks: Vec<Range<usize>> =
        (0..n).step_by(FORMAT_ROWS).map(|start| start..(start + FORMAT_ROWS).min(n)).collect();
    for batch in blocks.chunks(2 * rayon::current_num_threads().max(1)) {
        let texts: Vec<(Vec<u8>, io::Result<()>)> = batch
            .par_iter()
            .map(|rows| {
                let mut text = Vec::new();
                let written = write_rows(&mut text, dataset.time_base, &dataset.time, &columns, rows.clone());
                (text, written)
            })
            .collect();
        // A row that cannot be written ends the text where a row-by-row writer would stop.
        for (text, written) in texts {
            out.write_all(&text)?;
            written?;
        }
    }
    out.flush()
}

/// Rows formatted per task of [`write_csv`].
const FORMAT_ROWS: usize = 4096;

/// The header line of a dataset's CSV whose columns after the time hold channels of `kinds`,
/// in order, a kind's channels together: each is named by its kind and its number within it.
pub fn csv_header(time_base: TimeBase, kinds: impl IntoIterator<Item = ChannelKind>) -> Vec<u8> {
    let mut header = Vec::from(if time_base == TimeBase::Index { "k" } else { "t" });
    let mut previous = None;
    let mut channel = 0;
    for kind in kinds {
        channel = if previous == Some(kind) { channel + 1 } else { 1 };
        previous = Some(kind);
        header.extend_from_slice(format!(",{kind}{channel}").as_bytes());
    }
    header.push(b'\n');
    header
}

/// Rows of a dataset as they are made, to be written before the whole dataset exists: each
/// row's time and every channel's values, the channels in the order of [`csv_header`]'s
/// columns.
#[derive(Debug, Clone, PartialEq)]
pub struct CsvRows {
    /// How `time` is written.
    pub time_base: TimeBase,
    /// One per row.
    pub time: Vec<f64>,
    /// One per channel, each as long as `time`.
    pub columns: Vec<Vec<f64>>,
}

impl CsvRows {
    /// The rows' lines, as [`write_csv`] writes them.
    pub fn lines(&self) -> io::Result<Vec<u8>> {
        let columns: Vec<&[f64]> = self.columns.iter().map(Vec::as_slice).collect();
        let mut text = Vec::new();
        write_rows(&mut text, self.time_base, &self.time, &columns, 0..self.time.len())?;
        Ok(text)
    }
}

/// The lines of `rows`, each `time,values…\n`, onto `out`.
fn write_rows(
    out: &mut Vec<u8>,
    time_base: TimeBase,
    time: &[f64],
    columns: &[&[f64]],
    rows: Range<usize>,
) -> io::Result<()> {
    out.reserve(rows.len() * (1 + columns.len()) * 24);
    let mut text = NumberText::default();
    for k in rows {
        match time_base {
            TimeBase::Timestamp => write_timestamp(out, time[k])?,
            TimeBase::Index | TimeBase::Number => out.write_all(text.format(time[k]).as_bytes())?,
        }
        for column in columns {
            out.write_all(b",")?;
            out.write_all(text.format(column[k]).as_bytes())?;
        }
        out.write_all(b"\n")?;
    }
    Ok(())
}

/// The dataset as CSV text.
pub fn to_csv_string(dataset: &Dataset) -> String {
    let mut bytes = Vec::with_capacity(dataset.n_samples() * 16 * (1 + 3 * dataset.n_outputs() + dataset.n_inputs()));
    write_csv(dataset, &mut bytes).expect("writing to a Vec cannot fail");
    String::from_utf8(bytes).expect("the writer emits ASCII only")
}

/// Unix seconds as RFC 3339 UTC, to the nanosecond the reader kept.
fn write_timestamp<W: Write>(out: &mut W, seconds: f64) -> io::Result<()> {
    let whole = seconds.floor();
    let nanos = ((seconds - whole) * 1e9).round().min(999_999_999.0) as i32;
    let timestamp = jiff::Timestamp::new(whole as i64, nanos)
        .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, format!("time {seconds} is no timestamp: {e}")))?;
    write!(out, "{timestamp}")
}

/// Where a number's text is made: whole numbers as integers (`3`, not `3.0`), everything else
/// in the shortest form that reads back to the same f64 (zmij's, the form serde_json gives the
/// reports, a positive exponent as `1e+16`); `-0` keeps its sign so that the round trip is
/// exact; NaN (a missing sample) as an empty cell.
#[derive(Default)]
struct NumberText {
    shortest: zmij::Buffer,
    whole: itoa::Buffer,
}

impl NumberText {
    fn format(&mut self, value: f64) -> &str {
        if value.is_nan() {
            return "";
        }
        // Below 2^53 every whole f64 is an exact i64 and prints back to itself. The cast's
        // round trip tells a whole number without a call to `trunc`, which the baseline x86-64
        // target makes a function call, once per cell.
        let whole = value.abs() < 9.007_199_254_740_992e15 && (value as i64) as f64 == value;
        if whole && !(value == 0.0 && value.is_sign_negative()) {
            self.whole.format(value as i64)
        } else {
            self.shortest.format(value)
        }
    }
}
