//! Plain text, which needs no CSV tokeniser: without a quote or a carriage return apart from a
//! line's `\r\n`, a row is a line and its cells are what lies between its commas, and `memchr`
//! finds both many times faster than the `csv` crate's state machine walks the bytes.
//!
//! The text is read in blocks of [`BLOCK_BYTES`]. A block is cut where the `csv` crate's reader
//! would stand after a row that ends in the block (just past the first byte of the row's line
//! end): the part of a row or the blank lines after the cut are carried over to the next block,
//! and the text after a cut reads from there exactly as it would have read after that row. The
//! rows before the cut are split the same way into parts that the pool parses apart.
//!
//! Rows are given the line the `csv` crate gives them ([`csv::Position::line`]): the line its
//! reader stands on after the row above, so a row after blank lines, or every row of a `\r\n`
//! file, is reported on the line before its own. Errors name those lines whichever way a file
//! was read.

use memchr::{memchr, memchr_iter, memchr2_iter, memrchr, memrchr_iter};
use std::io::{self, Read};
use std::ops::Range;

/// Bytes read at a time: enough to split between the pool's threads many times over, few
/// enough that two blocks (the one parsed and the one read meanwhile) cost little memory.
pub(super) const BLOCK_BYTES: usize = 1 << 21;

/// Parts a block is split into per thread: a thread that has read the next block, or was
/// given the slower part, still finds parts left to take.
const PARTS_PER_THREAD: usize = 4;

/// Parts a block is split into, and so pieces of parsed values a reader keeps.
pub(super) fn n_parts() -> usize {
    rayon::current_num_threads().max(1) * PARTS_PER_THREAD
}

/// The text's source, and how reading it ended.
pub(super) struct Source<R> {
    reader: R,
    ended: bool,
    /// What the reader failed with, reported when the rows before it have been read.
    failure: Option<io::Error>,
}

impl<R: Read> Source<R> {
    pub fn new(reader: R) -> Self {
        Self { reader, ended: false, failure: None }
    }

    /// The source has no more text.
    pub fn ended(&self) -> bool {
        self.ended
    }

    /// Appends to `text` until it holds `size` bytes or the source ends or fails.
    fn fill(&mut self, text: &mut Vec<u8>, size: usize) {
        if self.ended || self.failure.is_some() {
            return;
        }
        let wanted = size.saturating_sub(text.len());
        text.reserve(wanted);
        match (&mut self.reader).take(wanted as u64).read_to_end(text) {
            Ok(read) => self.ended = read < wanted,
            Err(e) => self.failure = Some(e),
        }
    }
}

/// The rest of the source, as the `csv` crate would have read it: its failure comes where it
/// happened.
impl<R: Read> Read for Source<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if let Some(failure) = self.failure.take() {
            return Err(failure);
        }
        if self.ended {
            return Ok(0);
        }
        self.reader.read(buf)
    }
}

/// Text read from the source, from where the `csv` crate's reader would stand after the rows
/// before it.
#[derive(Default)]
pub(super) struct Block {
    pub text: Vec<u8>,
    /// The line `text` starts on.
    pub line: u64,
    /// The text's whole rows in parts, when they are plain; `None` when they are not, or when
    /// no row ends in the text (a line longer than a block, a block of blank lines).
    pub parts: Option<Vec<Part>>,
    /// The text is all that was left of the source.
    pub last: bool,
    /// Where the parts end; the rest is carried over.
    rows_end: usize,
    /// The line `text[rows_end..]` starts on.
    next_line: u64,
}

/// Whole lines of a block, parsed apart from the others.
pub(super) struct Part {
    pub range: Range<usize>,
    /// The line the part starts on.
    pub line: u64,
    /// The row just before the part, whose time the part's first row must follow.
    pub row_above: Option<Range<usize>>,
}

impl Block {
    /// The first `block_bytes` of `source`, which start on line 1.
    pub fn first<R: Read>(source: &mut Source<R>, block_bytes: usize) -> Self {
        let mut block = Self { line: 1, ..Self::default() };
        source.fill(&mut block.text, block_bytes);
        block
    }

    /// Drops the header, which the `csv` crate has read up to `after_header`, and finds the
    /// rows after it.
    pub fn start_after(&mut self, after_header: &csv::Position, last: bool) {
        let header_bytes = usize::try_from(after_header.byte()).expect("the header was read from this block");
        self.text.drain(..header_bytes);
        self.line = after_header.line();
        self.last = last;
        self.find_parts();
    }

    /// Takes over what `previous` carried over, reads on to `block_bytes` and finds the rows.
    pub fn follow<R: Read>(&mut self, previous: &Block, source: &mut Source<R>, block_bytes: usize) {
        self.text.clear();
        self.text.extend_from_slice(&previous.text[previous.rows_end..]);
        self.line = previous.next_line;
        source.fill(&mut self.text, block_bytes);
        self.last = source.ended();
        self.find_parts();
    }

    /// The bytes the parts hold.
    pub fn rows_bytes(&self) -> usize {
        self.rows_end
    }

    fn find_parts(&mut self) {
        let text = &self.text;
        let rows_end = if self.last {
            Some(text.len())
        } else {
            memrchr_iter(b'\n', text).find_map(|newline| after_row(text, newline)).map(|(_, end)| end)
        };
        self.parts = rows_end.filter(|&end| is_plain(text, end)).map(|end| {
            let (parts, next_line) = split(&text[..end], self.line, n_parts());
            self.rows_end = end;
            self.next_line = next_line;
            parts
        });
    }
}

/// `text[..end]` has no quote, and its carriage returns all end lines.
fn is_plain(text: &[u8], end: usize) -> bool {
    memchr2_iter(b'"', b'\r', &text[..end]).all(|at| text[at] == b'\r' && text.get(at + 1) == Some(&b'\n'))
}

/// When the line that ends at `text[newline]` holds more than whitespace: the row's cells, and
/// where the `csv` crate's reader stands after it (past a `\r`, or else past the `\n`).
fn after_row(text: &[u8], newline: usize) -> Option<(Range<usize>, usize)> {
    let start = memrchr(b'\n', &text[..newline]).map_or(0, |at| at + 1);
    let line = &text[start..newline];
    if line.trim_ascii().is_empty() {
        return None;
    }
    Some(match line.strip_suffix(b"\r") {
        Some(cells) => (start..start + cells.len(), newline),
        None => (start..newline, newline + 1),
    })
}

/// `rows` (starting on `line`) in up to `n` parts of about equal length, each cut after a row;
/// and the line after them.
fn split(rows: &[u8], mut line: u64, n: usize) -> (Vec<Part>, u64) {
    let mut parts = Vec::with_capacity(n);
    let (mut start, mut row_above) = (0, None);
    while start < rows.len() {
        let target = (rows.len() * (parts.len() + 1) / n).max(start + 1);
        let cut = if parts.len() + 1 < n && target < rows.len() {
            memchr_iter(b'\n', &rows[target..]).find_map(|at| after_row(rows, target + at))
        } else {
            None
        };
        let (end, next_row_above) = cut.map_or((rows.len(), None), |(row, end)| (end, Some(row)));
        parts.push(Part { range: start..end, line, row_above: row_above.take() });
        line += memchr_iter(b'\n', &rows[start..end]).count() as u64;
        (start, row_above) = (end, next_row_above);
    }
    (parts, line)
}

/// A row of plain text: the line without its line end, and the line it is reported on.
pub(super) struct PlainRow<'t> {
    pub cells: &'t [u8],
    pub line: u64,
}

/// A row's cells are a dozen bytes each: a plain loop finds their commas sooner than a vector
/// search, whose setup each short gap pays again.
impl PlainRow<'_> {
    /// How many cells the row has.
    pub fn n_cells(&self) -> usize {
        self.cells.iter().filter(|&&b| b == b',').count() + 1
    }

    pub fn cells(&self) -> impl Iterator<Item = &[u8]> {
        self.cells.split(|&b| b == b',')
    }
}

/// The rows of a part: every line but empty ones, which the `csv` crate passes over without a
/// record. A line of whitespace is a record to it, and so a row here.
pub(super) fn rows_of<'t>(text: &'t [u8], part: &Part) -> impl Iterator<Item = PlainRow<'t>> {
    let mut rest = &text[part.range.clone()];
    // The line of `rest`'s first byte, and the line the `csv` crate's reader stands on.
    let (mut line, mut reader_line) = (part.line, part.line);
    std::iter::from_fn(move || {
        while !rest.is_empty() {
            let (text, after) = match memchr(b'\n', rest) {
                Some(newline) => (&rest[..newline], &rest[newline + 1..]),
                None => (rest, &rest[rest.len()..]),
            };
            rest = after;
            let on = line;
            line += 1;
            let (cells, crlf) = text.strip_suffix(b"\r").map_or((text, false), |cells| (cells, true));
            if cells.is_empty() {
                continue;
            }
            let row = PlainRow { cells, line: reader_line };
            // Past a `\r\n`'s `\r` the reader is still on the row's line.
            reader_line = if crlf { on } else { on + 1 };
            return Some(row);
        }
        None
    })
}
