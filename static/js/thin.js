// @ts-check
// Long records drawn at the screen's resolution. A chart shows no more than a couple of points
// per pixel column, yet a 10^6-sample record sent whole is over 100 MB of JSON that kept the
// browser busy for seconds. The service sends a record thinned to each group's extremes
// (`…/plot`); zoomed in, the window comes again at the chart's resolution, down to every
// sample, and goes in place of its part of the whole record's view, so that the chart still
// spans the record when it is zoomed out. Pure functions of arrays: the plots use them, and
// the browser test checks them under Node.

/**
 * Columns of chart data: the time, then one array per line.
 * @typedef {(number | null)[][]} ChartData
 */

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
 * `whole` with the points it has within the time span of `part` replaced by `part`.
 * @param {ChartData} whole @param {ChartData} part @returns {ChartData}
 */
export function merged(whole, part) {
  const time = part[0];
  if (time.length === 0) return whole;
  const first = /** @type {number} */ (time[0]), last = /** @type {number} */ (time[time.length - 1]);
  const before = partitionPoint(whole[0], (t) => t < first);
  const after = partitionPoint(whole[0], (t) => t <= last);
  return whole.map((column, c) => [...column.slice(0, before), ...part[c], ...column.slice(after)]);
}
