use super::*;

fn read(text: &str) -> Result<Dataset, CsvError> {
    read_csv(text.as_bytes(), None, &CsvLimits::default())
}

#[test]
fn reads_the_standard_columns_in_any_order_and_case() {
    let data = read("K,y1,U1,r1,ym1\n0,1.5,2,3,1.25\n1,1.75,2.5,3,1.5\n").unwrap();
    assert_eq!(data.time, vec![0.0, 1.0]);
    assert_eq!(data.y.channel(0), &[1.5, 1.75]);
    assert_eq!(data.u.channel(0), &[2.0, 2.5]);
    assert_eq!(data.r.channel(0), &[3.0, 3.0]);
    assert_eq!(data.ym.as_ref().unwrap().channel(0), &[1.25, 1.5]);
}

#[test]
fn numbering_decides_the_channel_not_the_column_order() {
    let data = read("y2,y1,u1,r2,r1\n2,1,0,20,10\n2,1,0,20,10\n").unwrap();
    assert_eq!(data.y.channel(0), &[1.0, 1.0]);
    assert_eq!(data.y.channel(1), &[2.0, 2.0]);
    assert_eq!(data.r.channel(1), &[20.0, 20.0]);
    assert_eq!(data.time, vec![0.0, 1.0], "without k or t the time is the sample index");
    assert!(data.ym.is_none());
}

#[test]
fn errors_name_the_line_and_column_at_fault() {
    let cases: &[(&str, &str, &str)] = &[
        ("r1,u1,y1\n1,2,3\n1,x,3\n", "u1", "line 3"),
        ("r1,u1,y1\n1,2,3\n1,2,inf\n", "y1", "line 3"),
        ("r1,u1,y1\n1,2,3\n1,2\n", "csv", "line 3 has 2 fields"),
        ("r1,u1,y1\n1,2,3\n1,Comm Failure,3\n", "u1", "Bad Input"),
        ("t,r1,u1,y1\n0,1,2,3\n2026-12-01T00:01:00,1,2,3\n", "t", "a finite number"),
        ("t,r1,u1,y1\n2026-12-01T00:00:00,1,2,3\n3,1,2,3\n", "t", "an ISO 8601 timestamp"),
        ("t,r1,u1,y1\n,1,2,3\n1,1,2,3\n", "t", "a number or an ISO 8601 timestamp"),
        ("r1,u1,y2\n1,2,3\n", "y1", "y1 is missing"),
        ("r1,u1,foo\n1,2,3\n", "foo", "\"foo\""),
        ("r1,u1,y1,y1\n1,2,3,4\n", "y1", "more than once"),
        ("r1,r2,u1,y1\n1,1,2,3\n", "y2", "column y2 is missing"),
        ("r1,r2,u1,y1,y2,ym1\n1,1,2,3,4,5\n", "ym2", "column ym2 is missing"),
        ("r1,u1,y1,y2\n1,2,3,4\n", "r2", "column r2 is missing"),
        ("r1,u1\n1,2\n", "y", "no output columns"),
        ("r1,y1\n1,2\n", "u", "no input columns"),
        ("k,t,r1,u1,y1\n0,0,1,2,3\n", "t", "more than once"),
        ("r1,u1,y1\n1,2,3\n", "csv", "at least 2"),
        ("", "csv", "empty"),
    ];
    for (text, field, message) in cases {
        let err = read(text).unwrap_err();
        assert_eq!(err.field(), *field, "{text:?}: {err}");
        assert!(err.to_string().contains(message), "{text:?}: {err}");
    }
}

#[test]
fn a_file_without_y2_says_that_y2_is_missing_rather_than_counting_setpoints() {
    let error = read("k,r1,r2,u1,u2,y1\n0,1,1,2,2,3\n1,1,1,2,2,3\n").unwrap_err();
    assert_eq!(error.field(), "y2");
    assert_eq!(
        error.to_string(),
        "column y2 is missing: 2 setpoint columns (r) for 1 output column (y); each output needs one setpoint column"
    );
}

#[test]
fn a_time_column_that_repeats_or_goes_back_is_refused_at_its_line() {
    for (text, line, value) in [
        ("k,r1,u1,y1\n0,1,2,3\n2,1,2,3\n1,1,2,3\n", 4, "1"),
        ("k,r1,u1,y1\n0,1,2,3\n0,1,2,3\n", 3, "0"),
        ("t,r1,u1,y1\n2026-12-01T00:01:00Z,1,2,3\n2026-12-01T00:00:00Z,1,2,3\n", 3, "2026-12-01T00:00:00Z"),
    ] {
        let error = read(text).unwrap_err();
        assert_eq!(error, CsvError::TimeNotIncreasing { line, column: text[..1].into(), value: value.into() });
    }
    assert!(read("t,r1,u1,y1\n0,1,2,3\n0.5,1,2,3\n3,1,2,3\n").is_ok(), "irregular but increasing is data");
}

#[test]
fn empty_cells_nan_and_bad_quality_markers_are_missing_samples() {
    let data = read("r1,u1,y1\n1,2,3\n1,,NaN\n1,#N/A,bad input\n1,I/O Timeout,null\n").unwrap();
    let missing = |values: &[f64]| values.iter().map(|v| v.is_nan()).collect::<Vec<_>>();
    assert_eq!(missing(data.u.channel(0)), [false, true, true, true]);
    assert_eq!(missing(data.y.channel(0)), [false, true, true, true]);
    let only_questions = MissingMarkers(vec!["?".into()]);
    let marked = read_csv(b"r1,u1,y1\n1,?,3\n1,2,\n", None, &CsvLimits::default()).map(|_| ());
    assert!(marked.is_err(), "? is no default marker");
    let data = read_csv_marked(b"r1,u1,y1\n1,?,3\n1,2,\n", None, &CsvLimits::default(), &only_questions).unwrap();
    assert!(data.u.channel(0)[0].is_nan() && data.y.channel(0)[1].is_nan());
    let err = read_csv_marked(b"r1,u1,y1\n1,Bad,3\n", None, &CsvLimits::default(), &only_questions).unwrap_err();
    assert!(err.to_string().contains("one of: ?"), "{err}");
}

#[test]
fn a_marker_that_reads_as_a_number_marks_a_missing_sample_in_any_case() {
    let sentinels = MissingMarkers(vec![" -9999 ".into(), "1E30".into()]);
    let text = b"r1,u1,y1\n1,-9999,3\n1,2,1e30\n1,-9999.5,1E31\n";
    let data = read_csv_marked(text, None, &CsvLimits::default(), &sentinels).unwrap();
    assert!(data.u.channel(0)[0].is_nan() && data.y.channel(0)[1].is_nan());
    assert_eq!((data.u.channel(0)[2], data.y.channel(0)[2]), (-9999.5, 1e31), "near the sentinels are values");
    let data = read(std::str::from_utf8(text).unwrap()).unwrap();
    assert_eq!((data.u.channel(0)[0], data.y.channel(0)[1]), (-9999.0, 1e30), "without the markers they are values");
}

#[test]
fn a_time_column_holds_numbers_or_iso_timestamps_with_or_without_a_zone() {
    let numbers = read("t,r1,u1,y1\n0.5,1,2,3\n1,1,2,3\n").unwrap();
    assert_eq!((numbers.time_base, numbers.time.clone()), (TimeBase::Number, vec![0.5, 1.0]));
    assert_eq!(read("k,r1,u1,y1\n0,1,2,3\n1,1,2,3\n").unwrap().time_base, TimeBase::Index);
    let cases = [
        "2026-12-01T00:00:00\n2026-12-01T00:01:00",
        "2026-12-01 00:00:00\n2026-12-01 00:01:00",
        "2026-12-01T01:00:00+01:00\n2026-12-01T00:01:00Z",
        "2026-12-01T00:00:00.000Z\n2026-12-01T00:01:00.000Z",
    ];
    for case in cases {
        let (first, second) = case.split_once('\n').unwrap();
        let text = format!("t,r1,u1,y1\n{first},1,2,3\n{second},1,2,3\n");
        let data = read(&text).unwrap_or_else(|e| panic!("{case}: {e}"));
        assert_eq!(data.time_base, TimeBase::Timestamp, "{case}");
        assert_eq!(data.time[1] - data.time[0], 60.0, "{case}");
        assert_eq!(data.time[0], 1_796_083_200.0, "{case}: 2026-12-01T00:00:00Z");
    }
}

#[test]
fn timestamps_and_missing_samples_survive_a_round_trip() {
    let text = "t,r1,u1,y1\n2026-12-01T00:00:00Z,1,2,3\n2026-12-01T00:00:30.5Z,1,,3\n";
    let data = read(text).unwrap();
    let written = to_csv_string(&data);
    assert_eq!(written, "t,r1,u1,y1\n2026-12-01T00:00:00Z,1,2,3\n2026-12-01T00:00:30.5Z,1,,3\n");
    let back = read(&written).unwrap();
    assert_eq!((back.time.clone(), back.time_base), (data.time.clone(), TimeBase::Timestamp));
    assert!(back.u.channel(0)[1].is_nan());
}

#[test]
fn limits_stop_oversized_files() {
    let limits = CsvLimits { min_samples: 1, max_samples: 2, max_channels: 1 };
    let rows = read_csv(b"r1,u1,y1\n1,2,3\n1,2,3\n1,2,3\n", None, &limits).unwrap_err();
    assert_eq!(rows, CsvError::TooManyRows { limit: 2 });
    let channels = read_csv(b"r1,r2,u1,y1,y2\n1,1,2,3,3\n", None, &limits).unwrap_err();
    assert!(matches!(channels, CsvError::TooManyChannels { found: 2, limit: 1, .. }));
}

#[test]
fn a_mapping_reads_other_names_and_ignores_unmapped_columns() {
    let mapping = ColumnMapping {
        r: vec!["SP1".into()],
        u: vec!["MV1".into(), "MV2".into()],
        y: vec!["PV1".into()],
        ym: vec![],
        time: Some("minute".into()),
    };
    let text = "minute,tag,PV1,MV2,MV1,SP1\n10,a,1,2,3,4\n11,b,5,6,7,8\n";
    let data = read_csv(text.as_bytes(), Some(&mapping), &CsvLimits::default()).unwrap();
    assert_eq!(data.time, vec![10.0, 11.0]);
    assert_eq!(data.u.channel(0), &[3.0, 7.0]);
    assert_eq!(data.u.channel(1), &[2.0, 6.0]);
    let missing = ColumnMapping { y: vec!["PV9".into()], ..mapping };
    let err = read_csv(text.as_bytes(), Some(&missing), &CsvLimits::default()).unwrap_err();
    assert_eq!(err.field(), "columns.y");
}

#[test]
fn writing_then_reading_is_lossless() {
    let awkward = [0.1, -0.0, 1e-300, 123456789.12345679, -2.5e17, f64::MIN_POSITIVE, 3.0];
    let n = awkward.len();
    let y = Signals::from_channels(vec![awkward.to_vec(), awkward.iter().rev().copied().collect()]).unwrap();
    let data = Dataset::new(
        Some((0..n).map(|k| k as f64 * 0.5).collect()),
        Signals::zeros(2, n),
        Signals::from_channels(vec![awkward.iter().map(|v| v * 7.0).collect()]).unwrap(),
        y.clone(),
        Some(y),
    )
    .unwrap();
    let text = to_csv_string(&data);
    assert!(text.starts_with("k,r1,r2,u1,y1,y2,ym1,ym2\n"), "{text}");
    let back = read(&text).unwrap();
    for (a, b) in back.y.channel(0).iter().zip(data.y.channel(0)) {
        assert_eq!(a.to_bits(), b.to_bits());
    }
    assert_eq!(back, data);
    assert_eq!(to_csv_string(&back), text);
}

proptest::proptest! {
    /// A cell reads as the standard parser reads its text: the same value, or no number.
    #[test]
    fn a_cell_reads_as_the_standard_parser_reads_it(cell in "[0-9.eE+\\-naifINFty_x ]{1,14}") {
        let expected = cell.parse::<f64>().ok();
        let found = parse_number(cell.as_bytes());
        let same = match (expected, found) {
            (Some(a), Some(b)) => a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
            (a, b) => a.is_none() && b.is_none(),
        };
        proptest::prop_assert!(same, "{cell:?}: {expected:?} against {found:?}");
    }

    /// Every finite f64, whole or not, tiny or past 2^53, reads back to its own bits.
    #[test]
    fn any_finite_value_reads_back_to_its_own_bits(values in proptest::collection::vec(proptest::num::f64::NORMAL | proptest::num::f64::SUBNORMAL | proptest::num::f64::ZERO, 2..40)) {
        let n = values.len();
        let y = Signals::from_channels(vec![values.clone()]).unwrap();
        let data = Dataset::new(None, Signals::zeros(1, n), Signals::zeros(1, n), y, None).unwrap();
        let back = read(&to_csv_string(&data)).unwrap();
        for (a, b) in back.y.channel(0).iter().zip(&values) {
            proptest::prop_assert_eq!(a.to_bits(), b.to_bits());
        }
    }
}

#[test]
fn the_reference_fixture_reads_and_survives_a_round_trip() {
    let text = include_str!("../../../tests/fixtures/baseline_no_mismatch.csv");
    let data = read(text).unwrap();
    assert_eq!((data.n_samples(), data.n_inputs(), data.n_outputs()), (2000, 2, 2));
    assert!(data.ym.is_some());
    assert_eq!(read(&to_csv_string(&data)).unwrap(), data);
}

/// A CSV of `rows` rows `k,r1,u1,y1` whose values tell the row: `k, k/4, −k/8, k + 0.5`.
fn numbered_rows(rows: usize) -> String {
    let mut text = String::from("k,r1,u1,y1\n");
    for k in 0..rows {
        text.push_str(&format!("{k},{},{},{}\n", k as f64 / 4.0, -(k as f64) / 8.0, k as f64 + 0.5));
    }
    text
}

#[test]
fn a_file_of_many_batches_reads_every_row_in_order() {
    let rows = 10_007;
    let data = read(&numbered_rows(rows)).unwrap();
    assert_eq!(data.n_samples(), rows);
    for k in [0, 1, 2047, 2048, 2049, 5000, rows - 1] {
        assert_eq!(data.time[k], k as f64);
        assert_eq!(data.r.channel(0)[k], k as f64 / 4.0);
        assert_eq!(data.u.channel(0)[k], -(k as f64) / 8.0);
        assert_eq!(data.y.channel(0)[k], k as f64 + 0.5);
    }
}

#[test]
fn errors_past_the_first_batch_name_the_first_bad_row_wherever_the_rows_are_split() {
    let text = numbered_rows(9000);
    let lines: Vec<&str> = text.lines().collect();
    let with_line = |index: usize, replacement: &str| {
        let mut changed = lines.clone();
        changed[index] = replacement;
        changed.join("\n")
    };
    // Rows at and around the batches' and their pieces' edges.
    for row in [1, 1023, 1024, 1025, 2047, 2048, 2049, 3072, 4096, 6143, 8500] {
        // `lines[0]` is the header, on line 1 of the file.
        let (index, line) = (row + 1, row as u64 + 2);
        let previous = (row - 1).to_string();
        let repeated = with_line(index, &format!("{previous},1,2,3"));
        assert_eq!(
            read(&repeated).unwrap_err(),
            CsvError::TimeNotIncreasing { line, column: "k".into(), value: previous },
            "row {row}"
        );
        let text = with_line(index, &format!("{row},1,x,3"));
        // A later bad row does not hide the first.
        let text = text.replacen("\n8800,", "\n8800,y", 1);
        match read(&text).unwrap_err() {
            CsvError::NotNumeric { line: at, column, .. } => assert_eq!((at, column.as_str()), (line, "u1")),
            other => panic!("row {row}: {other}"),
        }
        let ragged = with_line(index, "1,2");
        assert!(matches!(read(&ragged).unwrap_err(), CsvError::Ragged { line: at, .. } if at == line));
    }
}

#[test]
fn cells_are_trimmed_and_blank_lines_and_crlf_endings_are_passed_over() {
    let data = read(" k , r1,u1 ,y1\r\n0 , 1.5,\t2, 3 \r\n   \r\n\r\n1,\" 2 \",NA , \r\n").unwrap();
    assert_eq!(data.time, vec![0.0, 1.0]);
    assert_eq!(data.r.channel(0), &[1.5, 2.0]);
    assert!(data.u.channel(0)[1].is_nan() && data.y.channel(0)[1].is_nan());
}

#[test]
fn a_stream_reads_as_the_same_bytes_whatever_its_size_is_thought_to_be() {
    let text = numbered_rows(5000);
    let whole = read(&text).unwrap();
    for hint in [0, 10, text.len(), 100 * text.len()] {
        let streamed =
            read_csv_from(text.as_bytes(), hint, None, &CsvLimits::default(), &MissingMarkers::default()).unwrap();
        assert_eq!(streamed, whole, "size hint {hint}");
    }
}

/// What a read gave, bit for bit: the values (NaN where a sample is missing) or the error.
fn outcome(read: &Result<Dataset, CsvError>) -> String {
    let bits = |values: &[f64]| values.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    match read {
        Ok(data) => {
            let groups = [Some(&data.r), Some(&data.u), Some(&data.y), data.ym.as_ref()];
            let channels: Vec<Option<Vec<Vec<u64>>>> =
                groups.iter().map(|group| group.map(|s| s.channels().iter().map(|c| bits(c)).collect())).collect();
            format!("{:?} {:?} {channels:?}", data.time_base, bits(&data.time))
        }
        Err(error) => format!("{error:?}"),
    }
}

/// `text` read in blocks of `block_bytes` and by the `csv` crate alone.
/// A read of `size_hint` bytes with the header's names and `limits`.
fn settings<'a>(size_hint: usize, limits: &'a CsvLimits, markers: &'a MissingMarkers) -> ReadSettings<'a> {
    ReadSettings { size_hint, mapping: None, limits, markers }
}

fn read_in_blocks_and_by_csv_crate(text: &[u8], limits: &CsvLimits, block_bytes: usize) -> (String, String) {
    let markers = MissingMarkers::default();
    let blocks = read_in_blocks(text, &settings(text.len(), limits, &markers), block_bytes);
    let tokenised = read_with_csv_crate(text, &settings(text.len(), limits, &markers));
    (outcome(&blocks), outcome(&tokenised))
}

/// One line of a generated file, rendered by [`generated_csv`].
#[derive(Debug, Clone)]
enum Line {
    Row([&'static str; 3]),
    Blank,
    Whitespace,
    Quoted([&'static str; 3]),
    Ragged,
    /// Two rows that only a lone `\r` divides.
    LoneCr([&'static str; 3]),
    /// A time at or before the row above's.
    Backwards,
    Timestamp,
    /// A row whose line starts with a byte order mark, which only the file's first line may.
    ByteOrderMark,
}

fn arbitrary_line() -> impl proptest::strategy::Strategy<Value = Line> {
    use proptest::prelude::*;
    let cell = prop_oneof![
        8 => proptest::sample::select(vec!["1", "-2.5", " 3 ", "0.1", "-0", "2e3", "\t4"]),
        1 => proptest::sample::select(vec!["", "NA", "nan", "Bad Input", "x", "1e400", "inf", "1,5"]),
    ];
    let cells = [cell.clone(), cell.clone(), cell];
    prop_oneof![
        12 => cells.clone().prop_map(Line::Row),
        1 => Just(Line::Blank),
        1 => Just(Line::Whitespace),
        1 => cells.clone().prop_map(Line::Quoted),
        1 => Just(Line::Ragged),
        1 => cells.prop_map(Line::LoneCr),
        1 => Just(Line::Backwards),
        1 => Just(Line::Timestamp),
        1 => Just(Line::ByteOrderMark),
    ]
}

/// A file of four columns, the first a time (or `r1`), whose rows' times increase unless a
/// line says otherwise.
fn generated_csv(header: &str, lines: &[(Line, bool)], last_ended: bool) -> String {
    let mut text = header.to_string();
    for (row, (line, crlf)) in lines.iter().enumerate() {
        text.push_str(if *crlf { "\r\n" } else { "\n" });
        let k = 2 * row + 10;
        match line {
            Line::Row([a, b, c]) => text.push_str(&format!("{k},{a},{b},{c}")),
            Line::Blank => {}
            Line::Whitespace => text.push_str(" \t "),
            Line::Quoted([a, b, c]) => text.push_str(&format!("{k},\"{a}\",{b},\"{c}\"")),
            Line::Ragged => text.push_str(&format!("{k},1")),
            Line::LoneCr([a, b, c]) => text.push_str(&format!("{k},{a},{b},{c}\r{}.5,{c},{b},{a}", k)),
            Line::Backwards => text.push_str(&format!("{},1,2,3", k - 3)),
            Line::Timestamp => text.push_str("2026-12-01T00:00:00Z,1,2,3"),
            Line::ByteOrderMark => text.push_str(&format!("\u{feff}{k},1,2,3")),
        }
    }
    if last_ended {
        text.push('\n');
    }
    text
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(400))]

    /// Read in blocks of any size, plain text split by the reader itself and the rest
    /// tokenised, a file gives the values or the error the `csv` crate alone gives.
    #[test]
    fn reading_in_blocks_gives_what_the_csv_crate_alone_gives(
        header in proptest::sample::select(vec!["k,r1,u1,y1", " t ,y1,u1,r1", "r1,u1,y1,ym1", "\"k\",r1,u1,y1", "\u{feff}k,r1,u1,y1", "\n\r\nk,r1,u1,y1"]),
        lines in proptest::collection::vec((arbitrary_line(), proptest::bool::ANY), 0..40),
        last_ended in proptest::bool::ANY,
        min_samples in 0..3usize,
        max_samples in 0..30usize,
        block_bytes in 8..120usize,
    ) {
        let text = generated_csv(header, &lines, last_ended);
        let limits = CsvLimits { min_samples, max_samples, max_channels: 32 };
        for block_bytes in [block_bytes, plain::BLOCK_BYTES] {
            let (blocks, tokenised) = read_in_blocks_and_by_csv_crate(text.as_bytes(), &limits, block_bytes);
            proptest::prop_assert_eq!(blocks, tokenised, "{:?} in blocks of {}", text, block_bytes);
        }
    }
}

#[test]
fn errors_at_and_around_every_block_boundary_are_those_the_csv_crate_finds() {
    let text = numbered_rows(40);
    let lines: Vec<&str> = text.lines().collect();
    let with_line = |index: usize, replacement: &str, ending: &str| {
        let mut changed = lines.clone();
        changed[index] = replacement;
        changed.join(ending) + ending
    };
    let row = 25;
    let variants = [
        with_line(row + 1, "25,1,x,3", "\n"),
        with_line(row + 1, "24,1,2,3", "\r\n"),
        with_line(row + 1, "25,1", "\n"),
        with_line(row + 1, "\n  \n\n25,1,x,3", "\r\n"),
        with_line(row + 1, "25,\"1\",x,3", "\n"),
        with_line(row + 1, "25,1,2,3\r25.5,1,x,3", "\n"),
    ];
    let limits = CsvLimits::default();
    for text in &variants {
        for block_bytes in 8..=text.len() + 1 {
            let (blocks, tokenised) = read_in_blocks_and_by_csv_crate(text.as_bytes(), &limits, block_bytes);
            assert_eq!(blocks, tokenised, "{text:?} in blocks of {block_bytes}");
        }
    }
    let at_a_boundary = variants[0].find("25,1,x").unwrap();
    let error =
        read_in_blocks(variants[0].as_bytes(), &settings(0, &limits, &MissingMarkers::default()), at_a_boundary);
    assert!(matches!(error, Err(CsvError::NotNumeric { line: 27, .. })), "{error:?}");
}

#[test]
fn a_quote_far_into_a_file_hands_the_rest_to_the_csv_crate_without_losing_a_row() {
    let text = numbered_rows(5000).replacen("\n4000,", "\n\"4000\",", 1);
    let limits = CsvLimits::default();
    let data =
        read_in_blocks(text.as_bytes(), &settings(text.len(), &limits, &MissingMarkers::default()), 4096).unwrap();
    assert_eq!(data.n_samples(), 5000);
    for k in [0, 3999, 4000, 4001, 4999] {
        assert_eq!((data.time[k], data.y.channel(0)[k]), (k as f64, k as f64 + 0.5));
    }
    let (blocks, tokenised) = read_in_blocks_and_by_csv_crate(text.as_bytes(), &limits, 4096);
    assert_eq!(blocks, tokenised);
}

/// A source that fails once it has given `text`.
struct FailingAfter<'t> {
    text: &'t [u8],
}

impl std::io::Read for FailingAfter<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.text.is_empty() {
            return Err(std::io::Error::other("the disk went away"));
        }
        self.text.read(buf)
    }
}

#[test]
fn a_source_that_fails_is_reported_at_the_row_the_csv_crate_reports_it() {
    let text = numbered_rows(300);
    let (limits, markers) = (CsvLimits::default(), MissingMarkers::default());
    for length in [0, 5, 11, 12, 100, 2000, text.len() - 1, text.len()] {
        let source = || FailingAfter { text: &text.as_bytes()[..length] };
        let blocks = read_in_blocks(source(), &settings(text.len(), &limits, &markers), 512);
        let tokenised = read_with_csv_crate(source(), &settings(text.len(), &limits, &markers));
        assert_eq!(outcome(&blocks), outcome(&tokenised), "failing after {length} bytes");
        assert!(matches!(blocks, Err(CsvError::Malformed { .. })), "{blocks:?}");
    }
}
