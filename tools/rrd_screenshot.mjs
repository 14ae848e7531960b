// Screenshots a Rerun web viewer page with Debian's chromium (software GL), for looking at what
// a user of the .rrd sees. Used by tools/rrd_screenshot.sh; needs npm `playwright-core`.
//
//   [CLICK=x,y] node tools/rrd_screenshot.mjs <viewer-url> <out.png> [wait_s=45] [WxH=1600x1000]
import { createRequire } from 'module';

// PLAYWRIGHT_DIR: the folder whose node_modules holds playwright-core.
const require = createRequire(process.env.PLAYWRIGHT_DIR ? `${process.env.PLAYWRIGHT_DIR}/package.json` : import.meta.url);
const { chromium } = require('playwright-core');

const [url, out, waitArg, sizeArg] = process.argv.slice(2);
if (!url || !out) {
  console.error('usage: rrd_screenshot.mjs <viewer-url> <out.png> [wait_s] [WxH]');
  process.exit(2);
}
const waitS = Number(waitArg ?? 45);
const [width, height] = (sizeArg ?? '1600x1000').split('x').map(Number);

const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM ?? '/usr/bin/chromium',
  args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--ignore-gpu-blocklist',
         '--disable-background-networking'],
});
try {
  const page = await browser.newPage({ viewport: { width, height } });
  page.on('console', (m) => { if (m.type() === 'error') console.error(`[viewer] ${m.text()}`); });
  await page.goto(url, { waitUntil: 'load', timeout: 60000 });
  await page.waitForTimeout(waitS * 1000);
  // CLICK: optional "x,y" page position to click before the screenshot (the viewer is one
  // canvas, so tabs and views are reached by position, e.g. the "depth" tab).
  if (process.env.CLICK) {
    const [x, y] = process.env.CLICK.split(',').map(Number);
    await page.mouse.click(x, y);
    await page.waitForTimeout(5000);
  }
  await page.screenshot({ path: out });
  console.log(`wrote ${out}`);
} finally {
  await browser.close();
}
