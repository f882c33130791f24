//! The rows of a CSV, read in batches. The reader has to go through the text in order, but the
//! cells of the rows it has read can be parsed anywhere: while it fills one batch of records,
//! the previous batch's cells are parsed, split between the pool's threads, and the values
//! appended in row order. Errors are those a row-by-row read would give, at the first row in
//! the file where one happens.

use super::{ChannelKind, CsvError, CsvLimits, Markers, Plan, Target, malformed, parse_cell, parse_time};
use crate::data::TimeBase;
use rayon::prelude::*;
use std::io::Read;

/// Records per batch: many enough that splitting one between threads pays, few enough that a
/// batch's text stays in cache.
const BATCH_ROWS: usize = 2048;

/// The values of the rows read so far, one vector per channel, and what the time column holds.
pub(super) struct Columns {
    pub time: Vec<f64>,
    pub channels: [Vec<Vec<f64>>; 4],
    /// Set by the first row with a time (or at once for a sample index); `None` without a
    /// time column.
    pub time_base: Option<TimeBase>,
}

impl Columns {
    fn new(plan: &Plan, capacity: usize) -> Self {
        let channel =
            |kind: ChannelKind| (0..plan.counts[kind.index()]).map(|_| Vec::with_capacity(capacity)).collect();
        Self {
            time: Vec::with_capacity(if plan.has_time { capacity } else { 0 }),
            channels: ChannelKind::ALL.map(channel),
            time_base: plan.time_is_index.then_some(TimeBase::Index),
        }
    }

    /// Rows held; every plan has an output column.
    pub fn n_rows(&self) -> usize {
        self.channels[ChannelKind::Y.index()][0].len()
    }

    fn reserve(&mut self, plan: &Plan, rows: usize) {
        if plan.has_time {
            self.time.reserve(rows);
        }
        self.channels.iter_mut().flatten().for_each(|channel| channel.reserve(rows));
    }

    /// Moves `piece`'s values to the end of these, leaving it empty for the next batch.
    fn append(&mut self, piece: &mut Columns) {
        self.time.append(&mut piece.time);
        for (ours, theirs) in self.channels.iter_mut().flatten().zip(piece.channels.iter_mut().flatten()) {
            ours.append(theirs);
        }
    }
}

/// Records read in one go, and what ended the batch short of [`BATCH_ROWS`].
struct Batch {
    records: Vec<csv::ByteRecord>,
    len: usize,
    /// The end of the text was reached.
    ended: bool,
    /// What the row after the batch's rows was refused for.
    error: Option<CsvError>,
}

impl Batch {
    fn new() -> Self {
        Self { records: vec![csv::ByteRecord::new(); BATCH_ROWS], len: 0, ended: false, error: None }
    }

    /// Nothing comes after this batch.
    fn is_last(&self) -> bool {
        self.ended || self.error.is_some()
    }

    /// Reads up to [`BATCH_ROWS`] data records, skipping blank lines; `rows_before` data rows
    /// came before them.
    fn fill<R: Read>(&mut self, reader: &mut csv::Reader<R>, plan: &Plan, limits: &CsvLimits, rows_before: usize) {
        self.len = 0;
        while self.len < BATCH_ROWS {
            let rows = rows_before + self.len;
            let record = &mut self.records[self.len];
            match reader.read_byte_record(record) {
                Ok(true) => {}
                Ok(false) => {
                    self.ended = true;
                    return;
                }
                Err(e) => {
                    self.error = Some(malformed(&e, rows as u64 + 2));
                    return;
                }
            }
            if record.len() != plan.names.len() {
                // A lone blank field is a line of whitespace.
                if record.len() == 1 && record[0].trim_ascii().is_empty() {
                    continue;
                }
                let line = record.position().map_or(rows as u64 + 2, csv::Position::line);
                self.error = Some(CsvError::Ragged { line, expected: plan.names.len(), found: record.len() });
                return;
            }
            if rows == limits.max_samples {
                self.error = Some(CsvError::TooManyRows { limit: limits.max_samples });
                return;
            }
            self.len += 1;
        }
    }
}

/// Everything a batch's cells are parsed with.
struct Parser<'p> {
    plan: &'p Plan,
    markers: &'p Markers<'p>,
}

impl Parser<'_> {
    /// Parses `records` (data rows `first_row..`) into `out`; `previous_time` is the time of
    /// the row before them, which the first must follow.
    fn parse(
        &self,
        records: &[csv::ByteRecord],
        first_row: usize,
        mut previous_time: Option<f64>,
        out: &mut Columns,
    ) -> Result<(), CsvError> {
        for (index, record) in records.iter().enumerate() {
            let line = record.position().map_or((first_row + index) as u64 + 2, csv::Position::line);
            for (column, (cell, target)) in record.iter().zip(&self.plan.targets).enumerate() {
                let Some(target) = target else { continue };
                let cell = cell.trim_ascii();
                let column = &self.plan.names[column];
                match *target {
                    Target::Time => {
                        let at = parse_time(cell, line, column, &mut out.time_base)?;
                        // Rows out of order or repeated would be read as a series they are not.
                        if previous_time.is_some_and(|previous| at <= previous) {
                            let value = String::from_utf8_lossy(cell).into_owned();
                            return Err(CsvError::TimeNotIncreasing { line, column: column.clone(), value });
                        }
                        previous_time = Some(at);
                        out.time.push(at);
                    }
                    Target::Channel(kind, channel) => {
                        out.channels[kind.index()][channel].push(parse_cell(cell, line, column, self.markers)?)
                    }
                }
            }
        }
        Ok(())
    }

    /// The time of `record`, when it has a readable one.
    fn time_of(&self, record: &csv::ByteRecord, base: Option<TimeBase>) -> Option<f64> {
        let column = self.plan.targets.iter().position(|t| matches!(t, Some(Target::Time)))?;
        parse_time(record.get(column)?.trim_ascii(), 0, "", &mut base.clone()).ok()
    }

    /// Parses `records` (data rows `first_row..`) split between `pieces`, each piece's values
    /// left in it; the error is that of the first row with one.
    fn parse_split(
        &self,
        records: &[csv::ByteRecord],
        first_row: usize,
        previous_time: Option<f64>,
        pieces: &mut [Columns],
    ) -> Result<(), CsvError> {
        let size = records.len().div_ceil(pieces.len()).max(1);
        let outcomes: Vec<Result<(), CsvError>> = pieces
            .par_iter_mut()
            .zip(records.par_chunks(size))
            .enumerate()
            .map(|(p, (piece, chunk))| {
                let start = p * size;
                // A row that fails to parse is an error of the piece before, which comes first.
                let previous = match start {
                    0 => previous_time,
                    _ => self.time_of(&records[start - 1], piece.time_base),
                };
                self.parse(chunk, first_row + start, previous, piece)
            })
            .collect();
        outcomes.into_iter().collect()
    }
}

/// Reads every data row after the header; `size_hint` is about the length of the text in bytes.
pub(super) fn read_rows<R: Read + Send>(
    reader: &mut csv::Reader<R>,
    plan: &Plan,
    size_hint: usize,
    limits: &CsvLimits,
    markers: &Markers<'_>,
) -> Result<Columns, CsvError> {
    let parser = Parser { plan, markers };
    let mut columns = Columns::new(plan, 0);
    let threads = rayon::current_num_threads().max(1);
    let mut pieces: Vec<Columns> = (0..threads).map(|_| Columns::new(plan, BATCH_ROWS.div_ceil(threads))).collect();
    let (mut current, mut next) = (Batch::new(), Batch::new());
    current.fill(reader, plan, limits, 0);
    // The first row decides what the time column holds, and so how every other row is read.
    let first = current.len.min(1);
    parser.parse(&current.records[..first], 0, None, &mut columns)?;
    pieces.iter_mut().for_each(|piece| piece.time_base = columns.time_base);
    if let Some(last) = current.records[..current.len].last().and_then(|r| r.position()) {
        // The first batch tells the length of a row, and so about how many rows there are.
        if current.ended || last.byte() == 0 {
            columns.reserve(plan, current.len);
        } else {
            let rows = (size_hint as f64 * current.len as f64 / last.byte() as f64 * 1.01) as usize + BATCH_ROWS;
            columns.reserve(plan, rows.min(limits.max_samples));
        }
    }
    let mut rows = first;
    let mut records = first..current.len;
    loop {
        let batch = &current.records[records.clone()];
        let previous_time = columns.time.last().copied();
        let (parsed, ()) = rayon::join(
            || parser.parse_split(batch, rows, previous_time, &mut pieces),
            || {
                if !current.is_last() {
                    next.fill(reader, plan, limits, rows + batch.len());
                }
            },
        );
        parsed?;
        for piece in &mut pieces {
            columns.append(piece);
        }
        rows += batch.len();
        if let Some(error) = current.error.take() {
            return Err(error);
        }
        if current.ended {
            return Ok(columns);
        }
        std::mem::swap(&mut current, &mut next);
        records = 0..current.len;
    }
}
