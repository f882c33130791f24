//! The rows of a CSV, read a block or a batch at a time while the one before is parsed.
//!
//! Plain text ([`super::plain`]) the reader splits itself: while the pool parses one block's
//! parts, the next block is read and cut into parts. Anything else (a quoted cell, a lone `\r`,
//! a line longer than a block) goes with the rest of the file through the `csv` crate, whose
//! tokeniser has to go through the text in order: while it fills one batch of records, the
//! previous batch's cells are parsed, split between the pool's threads. Both readers give rows
//! to the same parser ([`Row`]: cells and a line), and the values are appended in row order.
//! Errors are those a row-by-row read would give, at the first row in the file where one
//! happens.

use super::plain::{self, Block, Part, PlainRow, Source};
use super::{ChannelKind, CsvError, CsvLimits, Markers, Plan, Target, malformed, parse_cell, parse_time};
use crate::data::TimeBase;
use rayon::prelude::*;
use std::io::Read;

/// Records per batch: many enough that splitting one between threads pays, few enough that a
/// batch's text stays in cache.
const BATCH_ROWS: usize = 2048;

/// A row as the parser reads it, whichever reader split it from the text.
trait Row {
    /// The line the `csv` crate reports the row on.
    fn line(&self) -> u64;
    fn n_cells(&self) -> usize;
    fn cells(&self) -> impl Iterator<Item = &[u8]>;
}

impl Row for csv::ByteRecord {
    fn line(&self) -> u64 {
        self.position().expect("the reader gives every record it reads its position").line()
    }

    fn n_cells(&self) -> usize {
        self.len()
    }

    fn cells(&self) -> impl Iterator<Item = &[u8]> {
        self.iter()
    }
}

impl Row for PlainRow<'_> {
    fn line(&self) -> u64 {
        self.line
    }

    fn n_cells(&self) -> usize {
        PlainRow::n_cells(self)
    }

    fn cells(&self) -> impl Iterator<Item = &[u8]> {
        PlainRow::cells(self)
    }
}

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
    /// came before them, and `lines_before` lines before the text `reader` reads.
    fn fill<R: Read>(
        &mut self,
        reader: &mut csv::Reader<R>,
        lines_before: u64,
        parser: &Parser<'_>,
        limits: &CsvLimits,
        rows_before: usize,
    ) {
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
            if lines_before > 0 {
                let mut position =
                    record.position().expect("the reader gives every record it reads its position").clone();
                position.set_line(position.line() + lines_before);
                record.set_position(Some(position));
            }
            match parser.holds_data(record) {
                Ok(true) => {}
                Ok(false) => continue,
                Err(error) => {
                    self.error = Some(error);
                    return;
                }
            }
            if rows == limits.max_samples {
                self.error = Some(CsvError::TooManyRows { limit: limits.max_samples });
                return;
            }
            self.len += 1;
        }
    }
}

/// Everything a row's cells are parsed with.
struct Parser<'p> {
    plan: &'p Plan,
    markers: &'p Markers<'p>,
}

impl Parser<'_> {
    /// Whether `row` is a data row: a line of whitespace is passed over, a row of another
    /// length than the header refused.
    fn holds_data(&self, row: &impl Row) -> Result<bool, CsvError> {
        let (expected, found) = (self.plan.names.len(), row.n_cells());
        if found == expected {
            return Ok(true);
        }
        // A lone blank field is a line of whitespace.
        if found == 1 && row.cells().all(|cell| cell.trim_ascii().is_empty()) {
            return Ok(false);
        }
        Err(CsvError::Ragged { line: row.line(), expected, found })
    }

    /// Parses a data row into `out`; `previous_time` is the time of the row before, which it
    /// must follow, and becomes its own.
    fn parse_row(&self, row: &impl Row, previous_time: &mut Option<f64>, out: &mut Columns) -> Result<(), CsvError> {
        let line = row.line();
        for (column, (cell, target)) in row.cells().zip(&self.plan.targets).enumerate() {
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
                    *previous_time = Some(at);
                    out.time.push(at);
                }
                Target::Channel(kind, channel) => {
                    out.channels[kind.index()][channel].push(parse_cell(cell, line, column, self.markers)?)
                }
            }
        }
        Ok(())
    }

    /// Parses `records` into `out`; `previous_time` is the time of the row before them, which
    /// the first must follow.
    fn parse(
        &self,
        records: &[csv::ByteRecord],
        mut previous_time: Option<f64>,
        out: &mut Columns,
    ) -> Result<(), CsvError> {
        records.iter().try_for_each(|record| self.parse_row(record, &mut previous_time, out))
    }

    /// The time of `row`, when it has a readable one.
    fn time_of(&self, row: &impl Row, base: Option<TimeBase>) -> Option<f64> {
        let column = self.plan.targets.iter().position(|t| matches!(t, Some(Target::Time)))?;
        parse_time(row.cells().nth(column)?.trim_ascii(), 0, "", &mut base.clone()).ok()
    }

    /// Parses `records` split between `pieces`, each piece's values left in it; the error is
    /// that of the first row with one.
    fn parse_split(
        &self,
        records: &[csv::ByteRecord],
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
                self.parse(chunk, previous, piece)
            })
            .collect();
        outcomes.into_iter().collect()
    }

    /// Parses the rows of `part` of plain `text` into `out`, up to the first that fails.
    fn parse_part(&self, text: &[u8], part: &Part, mut previous_time: Option<f64>, out: &mut Columns) -> PartOutcome {
        let mut rows = 0;
        for row in plain::rows_of(text, part) {
            let parsed = match self.holds_data(&row) {
                Ok(true) => self.parse_row(&row, &mut previous_time, out),
                Ok(false) => continue,
                Err(error) => Err(error),
            };
            if let Err(error) = parsed {
                return PartOutcome { rows, error: Some(error) };
            }
            rows += 1;
        }
        PartOutcome { rows, error: None }
    }
}

/// How far a part of a plain block was parsed: its data rows accepted, and what the row after
/// them was refused for.
struct PartOutcome {
    rows: usize,
    error: Option<CsvError>,
}

impl PartOutcome {
    /// The error of the part's rows, which come after `rows_before` accepted ones: that of its
    /// first row with one, or the row limit if that row is past it. A row-by-row read checks
    /// the limit after a row's length and before its cells.
    fn into_result(self, rows_before: usize, limits: &CsvLimits) -> Result<(), CsvError> {
        let refused_row = rows_before + self.rows;
        let past_limit = match self.error {
            None | Some(CsvError::Ragged { .. }) => refused_row > limits.max_samples,
            Some(_) => refused_row >= limits.max_samples,
        };
        if past_limit {
            return Err(CsvError::TooManyRows { limit: limits.max_samples });
        }
        self.error.map_or(Ok(()), Err)
    }
}

/// Reads the data rows after the header, holding their values and the pieces its threads
/// parse into.
pub(super) struct RowReader<'p> {
    parser: Parser<'p>,
    limits: &'p CsvLimits,
    /// About the length of the text in bytes.
    size_hint: usize,
    columns: Columns,
    pieces: Vec<Columns>,
}

impl<'p> RowReader<'p> {
    pub fn new(plan: &'p Plan, markers: &'p Markers<'p>, limits: &'p CsvLimits, size_hint: usize) -> Self {
        let n_pieces = plain::n_parts();
        let pieces = (0..n_pieces).map(|_| Columns::new(plan, BATCH_ROWS.div_ceil(n_pieces))).collect();
        Self { parser: Parser { plan, markers }, limits, size_hint, columns: Columns::new(plan, 0), pieces }
    }

    /// The first row decides what the time column holds, and so how every later one is read,
    /// wherever the pieces parse it.
    fn share_time_base(&mut self) {
        let base = self.columns.time_base;
        self.pieces.iter_mut().for_each(|piece| piece.time_base = base);
    }

    /// Makes room for the rows of the whole text, judging from its first `rows` taking `bytes`.
    fn reserve_like(&mut self, rows: usize, bytes: u64) {
        let expected = (self.size_hint as f64 * rows as f64 / bytes as f64 * 1.01) as usize + BATCH_ROWS;
        self.columns.reserve(self.parser.plan, expected.min(self.limits.max_samples));
    }

    /// Reads the rows `reader` reads, which start after `lines_before` lines of the file.
    pub fn read_csv<R: Read + Send>(
        mut self,
        reader: &mut csv::Reader<R>,
        lines_before: u64,
    ) -> Result<Columns, CsvError> {
        let (mut current, mut next) = (Batch::new(), Batch::new());
        let mut rows = self.columns.n_rows();
        current.fill(reader, lines_before, &self.parser, self.limits, rows);
        let mut records = 0..current.len;
        if rows == 0 {
            let first = current.len.min(1);
            self.parser.parse(&current.records[..first], None, &mut self.columns)?;
            self.share_time_base();
            records.start = first;
            rows = first;
            if let Some(last) = current.records[..current.len].last().and_then(|r| r.position()) {
                // The first batch tells the length of a row, and so about how many rows there are.
                if current.ended || last.byte() == 0 {
                    self.columns.reserve(self.parser.plan, current.len);
                } else {
                    self.reserve_like(current.len, last.byte());
                }
            }
        }
        loop {
            let batch = &current.records[records.clone()];
            let previous_time = self.columns.time.last().copied();
            let (parsed, ()) = rayon::join(
                || self.parser.parse_split(batch, previous_time, &mut self.pieces),
                || {
                    if !current.is_last() {
                        next.fill(reader, lines_before, &self.parser, self.limits, rows + batch.len());
                    }
                },
            );
            parsed?;
            for piece in &mut self.pieces {
                self.columns.append(piece);
            }
            rows += batch.len();
            if let Some(error) = current.error.take() {
                return Err(error);
            }
            if current.ended {
                return Ok(self.columns);
            }
            std::mem::swap(&mut current, &mut next);
            records = 0..current.len;
        }
    }

    /// Reads the rows from `block` on, reading `source` on `block_bytes` at a time while the
    /// text is plain and handing the rest to the `csv` crate from the first block that is not.
    pub fn read_plain<R: Read + Send>(
        mut self,
        mut block: Block,
        mut source: Source<R>,
        block_bytes: usize,
    ) -> Result<Columns, CsvError> {
        let mut next = Block::default();
        loop {
            let Some(parts) = &block.parts else {
                // A first byte read on its own keeps the tokeniser from taking a BOM here for
                // the file's, which it would drop.
                let (first, rest) = block.text.split_at(block.text.len().min(1));
                let mut reader = super::csv_reader(first.chain(rest).chain(&mut source));
                return self.read_csv(&mut reader, block.line - 1);
            };
            let rows_before = self.columns.n_rows();
            let (parsed, ()) = rayon::join(
                || self.parse_block(&block.text, parts),
                || {
                    if !block.last {
                        next.follow(&block, &mut source, block_bytes);
                    }
                },
            );
            parsed?;
            if rows_before == 0 && self.columns.n_rows() > 0 {
                // The first rows tell the length of a row, and so about how many rows there are.
                self.reserve_like(self.columns.n_rows(), block.rows_bytes() as u64);
            }
            if block.last {
                return Ok(self.columns);
            }
            std::mem::swap(&mut block, &mut next);
        }
    }

    /// Parses the rows of a plain block's `parts`, the parts between the pool's threads.
    fn parse_block(&mut self, text: &[u8], mut parts: &[Part]) -> Result<(), CsvError> {
        if self.columns.n_rows() == 0 {
            let Some((first, rest)) = parts.split_first() else { return Ok(()) };
            self.parser.parse_part(text, first, None, &mut self.columns).into_result(0, self.limits)?;
            self.share_time_base();
            parts = rest;
        }
        let previous_time = self.columns.time.last().copied();
        let parser = &self.parser;
        let outcomes: Vec<PartOutcome> = self
            .pieces
            .par_iter_mut()
            .zip(parts.par_iter())
            .map(|(piece, part)| {
                // A row that fails to parse is an error of the part before, which comes first.
                let previous = match &part.row_above {
                    None => previous_time,
                    Some(cells) => parser.time_of(&PlainRow { cells: &text[cells.clone()], line: 0 }, piece.time_base),
                };
                parser.parse_part(text, part, previous, piece)
            })
            .collect();
        for (piece, outcome) in self.pieces.iter_mut().zip(outcomes) {
            outcome.into_result(self.columns.n_rows(), self.limits)?;
            self.columns.append(piece);
        }
        Ok(())
    }
}
