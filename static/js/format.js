// @ts-check
// Numbers and times as the page writes them: a real minus sign, four significant digits, and
// p-values no finer than double precision can tell apart.

/** @type {(x: unknown) => x is number} */
export const isNum = (x) => typeof x === 'number' && Number.isFinite(x);
const minus = (/** @type {string} */ text) => text.replace(/^-/, '−').replace(/e-/, 'e−');

/**
 * Four significant digits, exponent form for very large or small magnitudes.
 * @param {unknown} x @param {number} [digits] @returns {string}
 */
export function fmt(x, digits = 4) {
  if (!isNum(x)) return '—';
  if (x === 0) return '0';
  const a = Math.abs(x);
  if (a >= 1e5 || a < 1e-3) return minus(x.toExponential(Math.max(digits - 2, 1)));
  let s = x.toPrecision(digits);
  if (s.includes('e')) s = String(Number(s));
  if (s.includes('.')) s = s.replace(/0+$/, '').replace(/\.$/, '');
  return minus(s);
}

/** p-values: double precision cannot tell values below ~1e-15 apart from 0 in 1 − cdf. */
/** @param {unknown} p @returns {string} */
export function fmtP(p) {
  if (!isNum(p)) return '—';
  if (p < 1e-15) return '< 1e−15';
  if (p < 1e-3) return minus(p.toExponential(1));
  return p.toFixed(3);
}

/** @param {unknown} x @returns {string} */
export function fmtPct(x) {
  if (!isNum(x)) return '—';
  if (x > 99.99 && x < 100) return '> 99.99 %';
  const digits = Math.abs(x) >= 10 ? 1 : 2;
  return `${minus(x.toFixed(digits))} %`;
}

/** A factor as a signed change: 0.7692 → "−23.1 %". */
/** @param {number} factor @returns {string} */
export function signedPct(factor) {
  const pct = (factor - 1) * 100;
  const text = Math.abs(pct) >= 10 ? pct.toFixed(1) : pct.toFixed(2);
  return `${pct >= 0 ? '+' : '−'}${text.replace('-', '')} %`;
}

/** @param {string | null | undefined} iso @returns {string} */
export function fmtTime(iso) {
  if (!iso) return '—';
  const d = new Date(iso);
  return Number.isNaN(d.getTime()) ? iso : d.toLocaleString(undefined, { dateStyle: 'short', timeStyle: 'medium' });
}
