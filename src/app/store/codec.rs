//! The dataset blob: every sample of a dataset as little-endian `f64`, which is lossless,
//! about as small as the CSV and decodes with no parsing.

use super::StoreError;
use crate::data::{Dataset, TimeBase};
use crate::signal::Signals;

/// Blobs written before datasets knew what their time counts; read as a sample index, which
/// is what every analysis took them for.
pub(super) const BLOB_MAGIC_V1: &[u8; 4] = b"MPD1";
const BLOB_MAGIC: &[u8; 4] = b"MPD2";
const BLOB_HEADER: usize = 4 + 8 + 4 * 4;

/// `MPD2`, the sample count (u64) and the channel counts of r, u, y, ym (u32; ym 0 when
/// absent), then time, r, u, y, ym channel after channel, little-endian f64 (NaN where a sample
/// is missing), and last one byte: what the time counts (0 index, 1 number, 2 timestamp).
pub(super) fn encode_dataset(data: &Dataset) -> Vec<u8> {
    let n = data.n_samples();
    let groups = [Some(&data.r), Some(&data.u), Some(&data.y), data.ym.as_ref()];
    let channels: usize = groups.iter().flatten().map(|s| s.n_channels()).sum();
    let mut out = Vec::with_capacity(BLOB_HEADER + 8 * n * (1 + channels) + 1);
    out.extend_from_slice(BLOB_MAGIC);
    out.extend_from_slice(&(n as u64).to_le_bytes());
    for group in groups {
        out.extend_from_slice(&(group.map_or(0, Signals::n_channels) as u32).to_le_bytes());
    }
    let mut put = |values: &[f64]| values.iter().for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
    put(&data.time);
    for signals in groups.into_iter().flatten() {
        signals.channels().iter().for_each(|ch| put(ch));
    }
    out.push(match data.time_base {
        TimeBase::Index => 0,
        TimeBase::Number => 1,
        TimeBase::Timestamp => 2,
    });
    out
}

pub(super) fn decode_dataset(bytes: &[u8]) -> Result<Dataset, StoreError> {
    let corrupt = |what: &str| StoreError::Corrupt(format!("dataset blob: {what}"));
    let current = bytes.get(..4) == Some(BLOB_MAGIC.as_slice());
    if bytes.len() < BLOB_HEADER || !(current || &bytes[..4] == BLOB_MAGIC_V1) {
        return Err(corrupt("bad header"));
    }
    let (bytes, time_base) = if current {
        let (samples, tail) = bytes.split_at(bytes.len() - 1);
        let base = match tail[0] {
            0 => TimeBase::Index,
            1 => TimeBase::Number,
            2 => TimeBase::Timestamp,
            _ => return Err(corrupt("unknown time base")),
        };
        (samples, base)
    } else {
        (bytes, TimeBase::Index)
    };
    let u64_at = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().expect("8 bytes sliced"));
    let u32_at = |at: usize| u32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes sliced")) as usize;
    let n = usize::try_from(u64_at(4)).map_err(|_| corrupt("sample count"))?;
    let counts = [u32_at(12), u32_at(16), u32_at(20), u32_at(24)];
    let values = 1 + counts.iter().sum::<usize>();
    let expected = values.checked_mul(n).and_then(|v| v.checked_mul(8)).and_then(|v| v.checked_add(BLOB_HEADER));
    if expected != Some(bytes.len()) {
        return Err(corrupt("length does not match the header"));
    }
    let mut chunks = bytes[BLOB_HEADER..]
        .chunks_exact(8 * n.max(1))
        .map(|chunk| chunk.chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().expect("8-byte chunk"))).collect());
    let mut take = |count: usize| -> Result<Signals, StoreError> {
        let channels: Vec<Vec<f64>> = (&mut chunks).take(count).collect();
        Signals::from_channels(channels).map_err(|e| corrupt(&e.to_string()))
    };
    let time = take(1)?.into_channels().pop().unwrap_or_default();
    let (r, u, y) = (take(counts[0])?, take(counts[1])?, take(counts[2])?);
    let ym = if counts[3] > 0 { Some(take(counts[3])?) } else { None };
    Ok(Dataset::new(Some(time), r, u, y, ym).map_err(|e| corrupt(&e.to_string()))?.with_time_base(time_base))
}
