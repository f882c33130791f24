// @ts-check
// Long records drawn at the screen's resolution. A chart cannot show more than a couple of
// points per pixel column, yet a 10^6-sample record drawn whole kept the browser busy for
// seconds. Each column here shows the smallest and the largest value of the samples it
// covers, so every spike stays visible; zoomed in, the window is thinned again from the whole
// record, down to every sample. Pure functions of arrays: the plots use them, and the browser
// test checks them under Node.

/**
 * Columns of chart data: the time, then one array per line.
 * @typedef {(number | null)[][]} ChartData
 */

/**
 * The samples `from..to` in about `buckets` groups of consecutive samples: per group, the
 * time of its first and last sample and, for every line, its smallest and largest value in
 * the order they occur (null where the group has no recorded value). Every sample is kept
 * when there are no more than two per group.
 * @param {number[]} time @param {(number | null)[][]} lines @param {number} from @param {number} to
 * @param {number} buckets @returns {ChartData}
 */
export function envelope(time, lines, from, to, buckets) {
  const n = to - from;
  if (n <= 2 * buckets) return [time.slice(from, to), ...lines.map((line) => line.slice(from, to))];
  const t = new Array(2 * buckets);
  const out = lines.map(() => new Array(2 * buckets));
  for (let b = 0; b < buckets; b++) {
    const start = from + Math.floor((b * n) / buckets);
    const end = from + Math.floor(((b + 1) * n) / buckets);
    t[2 * b] = time[start];
    t[2 * b + 1] = time[end - 1];
    for (let c = 0; c < lines.length; c++) {
      const line = lines[c];
      let lo = null, hi = null, loAt = 0, hiAt = 0;
      for (let k = start; k < end; k++) {
        const v = line[k];
        if (v === null || v === undefined) continue;
        if (lo === null || v < lo) { lo = v; loAt = k; }
        if (hi === null || v > hi) { hi = v; hiAt = k; }
      }
      const [first, second] = loAt <= hiAt ? [lo, hi] : [hi, lo];
      out[c][2 * b] = first;
      out[c][2 * b + 1] = second;
    }
  }
  return [t, ...out];
}

/**
 * The first index of the increasing `array` whose value `before` does not hold for.
 * @param {(number | null)[]} array @param {(value: number) => boolean} before
 */
function partitionPoint(array, before) {
  let lo = 0, hi = array.length;
  while (lo < hi) {
    const mid = (lo + hi) >>> 1;
    if (before(/** @type {number} */ (array[mid]))) lo = mid + 1;
    else hi = mid;
  }
  return lo;
}

/**
 * The chart data for the time window `min..max`: the window's samples thinned to `buckets`
 * groups, the rest of the record taken from `overview` (the whole record's envelope), so that
 * the chart still spans the whole record when it is zoomed out again.
 * @param {number[]} time @param {(number | null)[][]} lines @param {ChartData} overview
 * @param {number} min @param {number} max @param {number} buckets @returns {ChartData}
 */
export function windowed(time, lines, overview, min, max, buckets) {
  // One sample beyond each edge, so that the lines run to the edges of the window.
  const from = Math.max(0, partitionPoint(time, (t) => t < min) - 1);
  const to = Math.min(time.length, partitionPoint(time, (t) => t <= max) + 1);
  const inside = envelope(time, lines, from, to, buckets);
  const before = partitionPoint(overview[0], (t) => t < time[from]);
  const after = partitionPoint(overview[0], (t) => t <= time[to - 1]);
  return overview.map((column, c) => [...column.slice(0, before), ...inside[c], ...column.slice(after)]);
}
