// Debian's headless Chromium as the browser test and the dashboard bench launch it, with a
// throwaway profile and nothing of its own on the network (updates, sync, first-run pages)
// to disturb what they check or time.

export const CHROMIUM = process.env.MPMSCOPE_CHROMIUM || '/usr/bin/chromium';

/**
 * A persistent context of playwright-core's `chromium` in `profile`, 1280×800, with `extra`
 * launch options.
 * @param {any} chromium @param {string} profile @param {object} [extra]
 */
export function launch(chromium, profile, extra = {}) {
  return chromium.launchPersistentContext(profile, {
    executablePath: CHROMIUM,
    headless: true,
    args: [
      '--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
      '--disable-background-networking', '--disable-component-update', '--disable-sync',
    ],
    viewport: { width: 1280, height: 800 },
    ...extra,
  });
}
