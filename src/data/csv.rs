//! CSV in and out of a [`Dataset`].
//!
//! Reading resolves the header once into a plan (which column feeds which channel), then reads
//! the rows a block at a time, parsing one block's cells in place on the pool while the next
//! is read (`rows`): no allocation per row or cell, so a million-row upload costs little more
//! than the values it carries, and a file is never held whole. Plain text (no quote, no lone
//! `\r`), which is what historians and [`write_csv`] produce, is split into rows and cells by
//! the reader itself (`plain`); the header, and the rest of a file from the first block that
//! is not plain, go through the `csv` crate, with the same results to the bit and the same
//! errors. Every failure names the line (1-based, the header being line 1, as the `csv`
//! crate counts it) and the column.
//!
//! Plants record bad-quality samples with markers ([`MissingMarkers`]) or leave the cell
//! empty: those cells are read as NaN, missing samples for [`super::prepare`] to fill and
//! exclude. A `t` column holds numbers or ISO 8601 timestamps, the first row deciding which.
//!
//! Writing emits `k,r1..,u1..,y1..,ym1..` (`t` instead of `k` when the data carry times) with
//! the shortest decimal form that reads back to the same `f64` and an empty cell where a sample
//! is missing, so CSV → [`Dataset`] → CSV → [`Dataset`] is lossless.

mod error;
mod plain;
mod rows;
mod write;

pub use error::CsvError;
pub use write::{CsvRows, csv_header, to_csv_string, write_csv};

use super::{Dataset, TimeBase};
use crate::signal::Signals;
use std::io::Read as _;

/// Which header columns feed which channels when they are not named `r1.., u1.., y1.., ym1..`.
///
/// Columns the mapping does not mention are ignored, so an export with extra tags can be read
/// as it is.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ColumnMapping {
    /// Setpoint columns, one per output, in output order.
    pub r: Vec<String>,
    /// Manipulated-input columns in input order.
    pub u: Vec<String>,
    /// Measured-output columns in output order.
    pub y: Vec<String>,
    /// The controller model's predictions, one per output; empty when the file has none.
    pub ym: Vec<String>,
    /// The sample index or time column, if any.
    pub time: Option<String>,
}

/// Cell texts that mean "no good value here" (compared without regard to ASCII case), besides
/// an empty cell and `NaN`, which always do. The default is what plant historians commonly
/// write for bad-quality samples.
#[derive(Debug, Clone, PartialEq)]
pub struct MissingMarkers(pub Vec<String>);

impl Default for MissingMarkers {
    fn default() -> Self {
        let markers = ["NA", "N/A", "#N/A", "null", "Bad", "Bad Input", "I/O Timeout", "Shutdown", "Comm Fail"];
        Self(markers.iter().map(|m| (*m).to_string()).collect())
    }
}

/// Bounds the reader enforces while it streams, so an oversized file fails early.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CsvLimits {
    /// Fewest data rows accepted.
    pub min_samples: usize,
    /// Most data rows accepted.
    pub max_samples: usize,
    /// Most channels accepted in each of `r`, `u`, `y`.
    pub max_channels: usize,
}

impl Default for CsvLimits {
    /// Two samples are the least that make a time series; the upper bounds are the service's
    /// defaults.
    fn default() -> Self {
        Self { min_samples: 2, max_samples: 1_000_000, max_channels: 32 }
    }
}

/// The four channel groups of a dataset, named as in its CSV header.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ChannelKind {
    /// Setpoints, `r1..`.
    R,
    /// Manipulated inputs (MVs), `u1..`.
    U,
    /// Measured outputs (CVs), `y1..`.
    Y,
    /// The controller model's predictions, `ym1..`.
    Ym,
}

impl ChannelKind {
    const ALL: [ChannelKind; 4] = [ChannelKind::R, ChannelKind::U, ChannelKind::Y, ChannelKind::Ym];

    /// The column prefix and the mapping key.
    pub fn prefix(self) -> &'static str {
        match self {
            ChannelKind::R => "r",
            ChannelKind::U => "u",
            ChannelKind::Y => "y",
            ChannelKind::Ym => "ym",
        }
    }

    fn describe(self) -> &'static str {
        match self {
            ChannelKind::R => "setpoint",
            ChannelKind::U => "input",
            ChannelKind::Y => "output",
            ChannelKind::Ym => "model prediction",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

impl std::fmt::Display for ChannelKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.prefix())
    }
}

/// Where each header column goes: `targets[c]` is the destination of column `c`.
struct Plan {
    names: Vec<String>,
    targets: Vec<Option<Target>>,
    counts: [usize; 4],
    has_time: bool,
    /// The time column is called `k`: a sample index, not a time.
    time_is_index: bool,
}

#[derive(Clone, Copy)]
enum Target {
    Time,
    Channel(ChannelKind, usize),
}

/// Reads a dataset from CSV bytes (UTF-8, comma-separated, header first; a BOM is skipped),
/// with the default markers of missing samples.
pub fn read_csv(bytes: &[u8], mapping: Option<&ColumnMapping>, limits: &CsvLimits) -> Result<Dataset, CsvError> {
    read_csv_marked(bytes, mapping, limits, &MissingMarkers::default())
}

/// [`read_csv`] with the given markers of missing samples.
pub fn read_csv_marked(
    bytes: &[u8],
    mapping: Option<&ColumnMapping>,
    limits: &CsvLimits,
    markers: &MissingMarkers,
) -> Result<Dataset, CsvError> {
    read_csv_from(bytes, bytes.len(), mapping, limits, markers)
}

/// [`read_csv_marked`] from a stream, such as a file, of about `size_hint` bytes: the text is
/// read a little at a time, so a large file costs the memory of its values, not of its text.
pub fn read_csv_from<R: std::io::Read + Send>(
    source: R,
    size_hint: usize,
    mapping: Option<&ColumnMapping>,
    limits: &CsvLimits,
    markers: &MissingMarkers,
) -> Result<Dataset, CsvError> {
    read_in_blocks(source, &ReadSettings { size_hint, mapping, limits, markers }, plain::BLOCK_BYTES)
}

/// What a read is given besides the text: [`read_csv_from`]'s arguments.
struct ReadSettings<'a> {
    size_hint: usize,
    mapping: Option<&'a ColumnMapping>,
    limits: &'a CsvLimits,
    markers: &'a MissingMarkers,
}

/// [`read_csv_from`], reading `block_bytes` at a time while the text is plain.
fn read_in_blocks<R: std::io::Read + Send>(
    source: R,
    settings: &ReadSettings<'_>,
    block_bytes: usize,
) -> Result<Dataset, CsvError> {
    let ReadSettings { size_hint, mapping, limits, markers } = *settings;
    let mut source = plain::Source::new(source);
    let mut block = plain::Block::first(&mut source, block_bytes);
    // The header may be quoted, so the `csv` crate reads it, from the first block.
    let mut header_reader = csv_reader(block.text.as_slice());
    let header = read_header(&mut header_reader)?;
    let after_header = header_reader.position().clone();
    if after_header.byte() == block.text.len() as u64 && !source.ended() {
        // A header that reaches the end of the block may go on past it.
        return read_with_csv_crate(block.text.as_slice().chain(source), settings);
    }
    let plan = plan_from_header(&header, mapping, limits)?;
    block.start_after(&after_header, source.ended());
    let markers = Markers::new(markers);
    let columns = rows::RowReader::new(&plan, &markers, limits, size_hint).read_plain(block, source, block_bytes)?;
    dataset_from_columns(&plan, columns, limits)
}

/// [`read_csv_from`] with every row tokenised by the `csv` crate.
fn read_with_csv_crate<R: std::io::Read + Send>(source: R, settings: &ReadSettings<'_>) -> Result<Dataset, CsvError> {
    let ReadSettings { size_hint, mapping, limits, markers } = *settings;
    let mut reader = csv_reader(source);
    let header = read_header(&mut reader)?;
    let plan = plan_from_header(&header, mapping, limits)?;
    let markers = Markers::new(markers);
    let columns = rows::RowReader::new(&plan, &markers, limits, size_hint).read_csv(&mut reader, 0)?;
    dataset_from_columns(&plan, columns, limits)
}

/// A reader of records, the header being the first: it may take over mid-file.
fn csv_reader<R: std::io::Read>(source: R) -> csv::Reader<R> {
    // Cells are trimmed here rather than by the reader, whose trimming copies every record.
    csv::ReaderBuilder::new().has_headers(false).flexible(true).buffer_capacity(1 << 18).from_reader(source)
}

fn read_header<R: std::io::Read>(reader: &mut csv::Reader<R>) -> Result<csv::ByteRecord, CsvError> {
    let mut header = csv::ByteRecord::new();
    reader.read_byte_record(&mut header).map_err(|e| malformed(&e, 1))?;
    Ok(header)
}

fn plan_from_header(
    header: &csv::ByteRecord,
    mapping: Option<&ColumnMapping>,
    limits: &CsvLimits,
) -> Result<Plan, CsvError> {
    if header.is_empty() || (header.len() == 1 && header[0].trim_ascii().is_empty()) {
        return Err(CsvError::Empty);
    }
    let names = header
        .iter()
        .map(|cell| String::from_utf8(cell.trim_ascii().to_vec()))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|_| CsvError::Malformed { line: 1, reason: "the header is not valid UTF-8".into() })?;
    let plan = match mapping {
        Some(mapping) => plan_from_mapping(names, mapping)?,
        None => plan_from_names(names)?,
    };
    plan.check_counts(limits)?;
    Ok(plan)
}

fn dataset_from_columns(plan: &Plan, columns: rows::Columns, limits: &CsvLimits) -> Result<Dataset, CsvError> {
    let rows = columns.n_rows();
    if rows < limits.min_samples {
        return Err(CsvError::TooFewRows { found: rows, min: limits.min_samples });
    }
    let [r, u, y, ym] = columns.channels.map(signals);
    let ym = (plan.counts[ChannelKind::Ym.index()] > 0).then_some(ym);
    let dataset = Dataset::new(plan.has_time.then_some(columns.time), r, u, y, ym)?;
    Ok(dataset.with_time_base(columns.time_base.unwrap_or(TimeBase::Index)))
}

fn signals(channels: Vec<Vec<f64>>) -> Signals {
    Signals::from_channels(channels).expect("every channel receives one value per accepted row")
}

/// [`MissingMarkers`] trimmed once, as every cell is compared with them.
struct Markers<'m> {
    texts: Vec<&'m str>,
    given: &'m MissingMarkers,
    /// Some marker reads as a finite number in some ASCII case (a historian's `-9999`), so a
    /// cell must be compared with the markers before it is read as a number.
    numeric: bool,
}

impl<'m> Markers<'m> {
    fn new(given: &'m MissingMarkers) -> Self {
        let texts: Vec<&str> = given.0.iter().map(|m| m.trim()).collect();
        // A cell equal to a marker but for case reads as the marker in lower case does: a
        // number's only letters are an exponent's and infinity's, read in either case.
        let numeric = texts.iter().any(|m| parse_number(m.to_ascii_lowercase().as_bytes()).is_some_and(f64::is_finite));
        Self { texts, given, numeric }
    }

    /// The cell (trimmed) is empty, `NaN` or one of the markers.
    fn matches(&self, cell: &[u8]) -> bool {
        cell.is_empty()
            || cell.eq_ignore_ascii_case(b"nan")
            || self.texts.iter().any(|m| m.as_bytes().eq_ignore_ascii_case(cell))
    }
}

/// A value, or NaN for a missing sample.
fn parse_cell(cell: &[u8], line: u64, column: &str, markers: &Markers<'_>) -> Result<f64, CsvError> {
    let not_numeric = || CsvError::NotNumeric {
        line,
        column: column.to_string(),
        value: String::from_utf8_lossy(cell).into_owned(),
        markers: markers.given.0.join(", "),
    };
    // A finite number is a value unless a marker reads as one: the comparisons with every
    // marker, made first, took two fifths of a long file's parsing.
    let number = parse_number(cell);
    if !markers.numeric
        && let Some(value) = number.filter(|v| v.is_finite())
    {
        return Ok(value);
    }
    if markers.matches(cell) {
        return Ok(f64::NAN);
    }
    let value = number.ok_or_else(not_numeric)?;
    if value.is_finite() {
        Ok(value)
    } else {
        Err(CsvError::NotFinite { line, column: column.to_string(), value: String::from_utf8_lossy(cell).into_owned() })
    }
}

/// `cell` as a number, read as `str::parse::<f64>` reads it (the tests hold the two to the same
/// answers), from the bytes themselves: reading a file's cells took about twice as long
/// through the UTF-8 check and the standard parser.
fn parse_number(cell: &[u8]) -> Option<f64> {
    fast_float2::parse(cell).ok()
}

/// A time: a number, or an ISO 8601 timestamp as Unix seconds; `base` is set by the first row
/// and every later row must be of the same kind.
fn parse_time(cell: &[u8], line: u64, column: &str, base: &mut Option<TimeBase>) -> Result<f64, CsvError> {
    let number = || parse_number(cell).filter(|v| v.is_finite());
    let timestamp = || parse_timestamp(std::str::from_utf8(cell).unwrap_or_default());
    let (value, found) = match *base {
        Some(TimeBase::Index | TimeBase::Number) => (number(), None),
        Some(TimeBase::Timestamp) => (timestamp(), None),
        None => match number() {
            Some(value) => (Some(value), Some(TimeBase::Number)),
            None => (timestamp(), Some(TimeBase::Timestamp)),
        },
    };
    let expected = match base.or(found) {
        Some(TimeBase::Timestamp) => "an ISO 8601 timestamp",
        _ => "a finite number",
    };
    let value = value.ok_or_else(|| CsvError::NotTime {
        line,
        column: column.to_string(),
        value: String::from_utf8_lossy(cell).into_owned(),
        expected: if base.is_none() { "a number or an ISO 8601 timestamp" } else { expected },
    })?;
    *base = base.or(found);
    Ok(value)
}

/// `2026-12-01T00:00:00Z`, `…+01:00`, or without a zone (read as UTC: only the spacing matters);
/// `T` or a space between date and time.
fn parse_timestamp(text: &str) -> Option<f64> {
    let timestamp = text.parse::<jiff::Timestamp>().ok().or_else(|| {
        let civil = text.parse::<jiff::civil::DateTime>().ok()?;
        jiff::tz::TimeZone::UTC.to_timestamp(civil).ok()
    })?;
    Some(timestamp.as_second() as f64 + f64::from(timestamp.subsec_nanosecond()) * 1e-9)
}

fn malformed(error: &csv::Error, fallback_line: u64) -> CsvError {
    let line = error.position().map_or(fallback_line, csv::Position::line);
    let reason = match error.kind() {
        csv::ErrorKind::Utf8 { .. } => "the text is not valid UTF-8".to_string(),
        csv::ErrorKind::Io(e) => e.to_string(),
        _ => error.to_string(),
    };
    CsvError::Malformed { line, reason }
}

/// `r3` → (`R`, 3); `YM12` → (`Ym`, 12). Channel numbers start at 1.
fn parse_channel_name(name: &str) -> Option<(ChannelKind, usize)> {
    let lower = name.to_ascii_lowercase();
    // `ym` before `y`, or `ym1` would read as `y` followed by garbage.
    let (kind, digits) = [ChannelKind::Ym, ChannelKind::R, ChannelKind::U, ChannelKind::Y]
        .into_iter()
        .find_map(|kind| lower.strip_prefix(kind.prefix()).map(|rest| (kind, rest.to_string())))?;
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) || digits.starts_with('0') {
        return None;
    }
    digits.parse().ok().map(|number| (kind, number))
}

fn plan_from_names(names: Vec<String>) -> Result<Plan, CsvError> {
    let mut targets = Vec::with_capacity(names.len());
    let mut numbers: [Vec<(usize, usize)>; 4] = Default::default();
    let (mut has_time, mut time_is_index) = (false, false);
    for (column, name) in names.iter().enumerate() {
        let target = if name.eq_ignore_ascii_case("k") || name.eq_ignore_ascii_case("t") {
            if has_time {
                return Err(CsvError::DuplicateColumn { column: name.clone() });
            }
            has_time = true;
            time_is_index = name.eq_ignore_ascii_case("k");
            Target::Time
        } else {
            let (kind, number) =
                parse_channel_name(name).ok_or_else(|| CsvError::UnknownColumn { column: name.clone() })?;
            let seen = &mut numbers[kind.index()];
            if seen.iter().any(|&(n, _)| n == number) {
                return Err(CsvError::DuplicateColumn { column: name.clone() });
            }
            seen.push((number, column));
            // Resolved to the channel index once every number is known.
            Target::Channel(kind, number)
        };
        targets.push(Some(target));
    }
    let mut counts = [0; 4];
    for kind in ChannelKind::ALL {
        let seen = &numbers[kind.index()];
        if let Some(missing) = (1..=seen.len()).find(|n| !seen.iter().any(|&(m, _)| m == *n)) {
            return Err(CsvError::ChannelGap { kind, column: format!("{kind}{missing}") });
        }
        counts[kind.index()] = seen.len();
    }
    for target in targets.iter_mut().flatten() {
        if let Target::Channel(_, number) = target {
            *number -= 1;
        }
    }
    Ok(Plan { names, targets, counts, has_time, time_is_index })
}

fn plan_from_mapping(names: Vec<String>, mapping: &ColumnMapping) -> Result<Plan, CsvError> {
    let mut targets: Vec<Option<Target>> = vec![None; names.len()];
    let mut assign = |kind: &'static str, column: &str, target: Target| -> Result<(), CsvError> {
        let index = names
            .iter()
            .position(|name| name == column.trim())
            .ok_or_else(|| CsvError::MappedColumnMissing { kind, column: column.to_string() })?;
        if names.iter().filter(|name| *name == column.trim()).count() > 1 || targets[index].is_some() {
            return Err(CsvError::DuplicateColumn { column: column.to_string() });
        }
        targets[index] = Some(target);
        Ok(())
    };
    let groups = [
        (ChannelKind::R, &mapping.r),
        (ChannelKind::U, &mapping.u),
        (ChannelKind::Y, &mapping.y),
        (ChannelKind::Ym, &mapping.ym),
    ];
    let mut counts = [0; 4];
    for (kind, columns) in groups {
        for (channel, column) in columns.iter().enumerate() {
            assign(kind.prefix(), column, Target::Channel(kind, channel))?;
        }
        counts[kind.index()] = columns.len();
    }
    if let Some(column) = &mapping.time {
        assign("time", column, Target::Time)?;
    }
    let time_is_index = mapping.time.as_deref().is_some_and(|name| name.trim().eq_ignore_ascii_case("k"));
    Ok(Plan { names, targets, counts, has_time: mapping.time.is_some(), time_is_index })
}

impl Plan {
    fn check_counts(&self, limits: &CsvLimits) -> Result<(), CsvError> {
        let count = |kind: ChannelKind| self.counts[kind.index()];
        for kind in [ChannelKind::Y, ChannelKind::U, ChannelKind::R] {
            if count(kind) == 0 {
                return Err(CsvError::NoChannels { kind });
            }
            if count(kind) > limits.max_channels {
                return Err(CsvError::TooManyChannels { kind, found: count(kind), limit: limits.max_channels });
            }
        }
        let outputs = count(ChannelKind::Y);
        for kind in [ChannelKind::R, ChannelKind::Ym] {
            let found = count(kind);
            if found != outputs && !(kind == ChannelKind::Ym && found == 0) {
                return Err(CsvError::ChannelCount { kind, expected: outputs, found });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
