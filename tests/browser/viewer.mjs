// Drives headless Chromium against a running pcs viewer and checks what a
// person would: four cameras live above 20 fps, points drawn on the canvas,
// and a stopped camera shown offline. Run by tests/tests/viewer_browser.rs:
//
//   node viewer.mjs URL --stop-pid PID --stop-camera ID [--screenshot FILE]
//
// PID is a process of camera ID's chain (its acquire stage); it gets
// SIGSTOP and, at the end, SIGCONT. Prints one JSON line of figures on
// stdout; exits 1 naming the failed check.
import { chromium } from 'playwright-core';

function parseArgs(argv) {
  const out = { url: argv[0], cameras: 4, minFps: 20 };
  for (let i = 1; i < argv.length; i += 2) {
    const [k, v] = [argv[i], argv[i + 1]];
    if (k === '--stop-pid') out.stopPid = Number(v);
    else if (k === '--stop-camera') out.stopCamera = Number(v);
    else if (k === '--screenshot') out.screenshot = v;
    else if (k === '--cameras') out.cameras = Number(v);
    else throw new Error(`unknown option ${k}`);
  }
  if (!out.url || !out.stopPid || !out.stopCamera) {
    throw new Error('usage: viewer.mjs URL --stop-pid PID --stop-camera ID [--screenshot FILE]');
  }
  return out;
}

const args = parseArgs(process.argv.slice(2));
const figures = {};
let stopped = false;

function fail(what) {
  throw new Error(`CHECK FAILED: ${what}`);
}

const rows = (page) => page.$$eval('#cameras tbody tr', (trs) => trs.map((tr) => ({
  camera: Number(tr.dataset.camera),
  online: tr.dataset.online === 'true',
  fps: Number(tr.dataset.fps),
  state: tr.querySelector('td.state').textContent,
})));

async function waitFor(what, timeoutMs, check) {
  const deadline = Date.now() + timeoutMs;
  let last;
  while (Date.now() < deadline) {
    last = await check();
    if (last.ok) return last;
    await new Promise((r) => setTimeout(r, 200));
  }
  fail(`${what} within ${timeoutMs} ms; last seen: ${JSON.stringify(last)}`);
}

// Playwright gives the browser a fresh temporary profile of its own.
const browser = await chromium.launch({
  executablePath: process.env.PCS_CHROMIUM || '/usr/bin/chromium',
  headless: true,
  args: [
    '--no-sandbox', '--disable-gpu', '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
    '--disable-quic', '--no-first-run', '--disable-background-networking',
    '--disable-component-update', '--disable-sync',
  ],
});
try {
  const page = await browser.newPage({ viewport: { width: 1440, height: 810 } });
  const pageErrors = [];
  page.on('pageerror', (e) => pageErrors.push(String(e)));
  page.on('console', (m) => { if (m.type() === 'error') pageErrors.push(m.text()); });
  await page.goto(args.url);

  const live = await waitFor(`${args.cameras} cameras online above ${args.minFps} fps`, 30000, async () => {
    const r = await rows(page);
    return { ok: r.length === args.cameras && r.every((c) => c.online && c.fps > args.minFps), rows: r };
  });
  figures.fps = live.rows.map((c) => c.fps);

  const drawn = await waitFor('points drawn', 10000, async () => {
    const n = await page.evaluate(() => window.pcsViewer.drawnPoints);
    return { ok: n > 1000, drawnPoints: n };
  });
  figures.points_drawn = drawn.drawnPoints;
  figures.display_fps = await page.evaluate(() => window.pcsViewer.displayFps);
  // pcs up runs vision: the six robots and the ball of the simulated match.
  const seen = await waitFor('robots and ball from pcs vision', 10000, async () => {
    const d = await page.evaluate(() => window.pcsViewer.detections);
    return { ok: d && d.robots.length >= 5 && d.balls.length >= 1, detections: d };
  });
  figures.detected_robots = seen.detections.robots.length;
  figures.detected_balls = seen.detections.balls.length;
  figures.bytes_per_message = await page.evaluate(() => window.pcsViewer.status.viewer.bytes_per_message);

  if (args.screenshot) {
    // Let the panel show a full second of recent figures first.
    await page.waitForTimeout(2000);
    await page.screenshot({ path: args.screenshot });
  }

  // Only the points: no field, each camera in its own bright colour.
  await page.uncheck('#show-field');
  await page.selectOption('#colour-mode', 'camera');
  await page.waitForTimeout(500);
  const shot = (await page.locator('#view canvas').screenshot()).toString('base64');
  const pixels = await page.evaluate(async (b64) => {
    const img = new Image();
    img.src = `data:image/png;base64,${b64}`;
    await img.decode();
    const c = document.createElement('canvas');
    c.width = img.width; c.height = img.height;
    const ctx = c.getContext('2d');
    ctx.drawImage(img, 0, 0);
    const d = ctx.getImageData(0, 0, c.width, c.height).data;
    let lit = 0;
    // The page's background is #181a1e.
    for (let i = 0; i < d.length; i += 4) {
      if (Math.abs(d[i] - 0x18) + Math.abs(d[i + 1] - 0x1a) + Math.abs(d[i + 2] - 0x1e) > 40) lit++;
    }
    return { lit, total: c.width * c.height };
  }, shot);
  figures.non_background_pixels = pixels.lit;
  figures.canvas_pixels = pixels.total;
  if (pixels.lit < 3000) fail(`only ${pixels.lit} of ${pixels.total} canvas pixels are not background`);

  process.kill(args.stopPid, 'SIGSTOP');
  stopped = true;
  const stopAt = Date.now();
  const off = await waitFor(`camera ${args.stopCamera} shown offline, the others online`, 5000, async () => {
    const r = await rows(page);
    const cam = r.find((c) => c.camera === args.stopCamera);
    const others = r.filter((c) => c.camera !== args.stopCamera);
    return {
      ok: cam && !cam.online && cam.state === 'OFFLINE' && others.every((c) => c.online),
      rows: r,
    };
  });
  figures.offline_after_ms = Date.now() - stopAt;
  figures.rows_after_stop = off.rows;
  // The others keep streaming without the stopped camera. Counted as
  // messages arriving, not as a rate: a loaded machine may be slow.
  const before = await page.evaluate(() => window.pcsViewer.messages);
  const streamStart = Date.now();
  await waitFor('10 more cloud messages after the stop', 15000, async () => {
    const n = (await page.evaluate(() => window.pcsViewer.messages)) - before;
    return { ok: n >= 10, messages_since_stop: n };
  });
  figures.ms_for_10_messages_after_stop = Date.now() - streamStart;
  if (pageErrors.length > 0) fail(`errors on the page: ${pageErrors.join('; ')}`);
  console.log(JSON.stringify(figures));
} finally {
  if (stopped) {
    try { process.kill(args.stopPid, 'SIGCONT'); } catch { /* already gone */ }
  }
  await browser.close();
}
