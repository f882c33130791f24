// @ts-check
// Building and finding elements from parts, never from markup strings (the content security
// policy and the data's own text both forbid parsing them), and the ARIA tab lists.

const SVGNS = 'http://www.w3.org/2000/svg';

// The page's own markup decides what kind of element a selector finds: `any`, so that a caller
// reads `.value` of an input without a cast at every use.
/** @type {(selector: string, root?: ParentNode) => any} */
export const $ = (selector, root = document) => root.querySelector(selector);
/** @type {(selector: string, root?: ParentNode) => any[]} */
export const $$ = (selector, root = document) => Array.from(root.querySelectorAll(selector));

/** @typedef {Record<string, any>} Attrs class, text, dataset, on<event> handlers, attributes */
/** @typedef {Node | string | number | null | undefined | false | any[]} Child nested arrays flatten */

/**
 * Element builder: attrs may hold class, text, html-free children, dataset, on<event>.
 * @param {string} tag @param {Attrs} [attrs] @param {...Child} children @returns {any}
 */
export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  applyAttrs(node, attrs);
  appendAll(node, children);
  return node;
}

/** @param {string} tag @param {Attrs} [attrs] @param {...Child} children @returns {any} */
export function svgEl(tag, attrs = {}, ...children) {
  const node = document.createElementNS(SVGNS, tag);
  applyAttrs(node, attrs);
  appendAll(node, children);
  return node;
}

/** @param {HTMLElement | SVGElement} node @param {Attrs} attrs */
function applyAttrs(node, attrs) {
  for (const [key, value] of Object.entries(attrs || {})) {
    if (value === undefined || value === null || value === false) continue;
    if (key === 'text') node.textContent = value;
    else if (key === 'dataset') Object.assign(node.dataset, value);
    else if (key.startsWith('on') && typeof value === 'function') node.addEventListener(key.slice(2), value);
    else node.setAttribute(key, value === true ? '' : String(value));
  }
}

/** @param {Element} node @param {Child[]} children */
function appendAll(node, children) {
  for (const child of children.flat(Infinity)) {
    if (child === null || child === undefined || child === false) continue;
    node.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
}

/** @param {HTMLElement} node @param {string} text */
export function setStatus(node, text) {
  node.textContent = text;
}

/** Tabs that follow the ARIA pattern: click or arrow keys select, only the selected tab is in
 * the tab order. Returns the function that selects a tab. */
/**
 * @param {HTMLElement} tablist @param {(tab: HTMLElement) => void} [onChange]
 * @returns {(tab: HTMLElement) => void}
 */
export function setupTabs(tablist, onChange) {
  const tabs = $$('[role="tab"]', tablist);
  const select = (tab) => {
    for (const t of tabs) {
      const on = t === tab;
      t.setAttribute('aria-selected', String(on));
      t.tabIndex = on ? 0 : -1;
      document.getElementById(t.getAttribute('aria-controls')).hidden = !on;
    }
    onChange?.(tab);
  };
  tablist.addEventListener('click', (e) => {
    const tab = /** @type {HTMLElement} */ (e.target).closest('[role="tab"]');
    if (tab) select(tab);
  });
  tablist.addEventListener('keydown', (e) => {
    const index = tabs.indexOf(document.activeElement);
    if (index < 0) return;
    const step = { ArrowRight: 1, ArrowLeft: -1, Home: -index, End: tabs.length - 1 - index }[e.key];
    if (step === undefined) return;
    e.preventDefault();
    const next = tabs[(index + step + tabs.length) % tabs.length];
    next.focus();
    select(next);
  });
  return select;
}
