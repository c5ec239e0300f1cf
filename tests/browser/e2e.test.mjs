// End to end, as a lab engineer: headless Chromium (Debian's `chromium`)
// drives the page `stickslip serve` serves at `/` against a real server
// with its own SQLite database. Screenshots of each screen go to
// tests/browser/screenshots/ (not committed).
//
// STICKSLIP_BIN names the binary (default: target/debug/stickslip);
// CHROMIUM the browser (default: /usr/bin/chromium).

import { test, before, after } from "node:test";
import assert from "node:assert/strict";
import { spawn, execFileSync } from "node:child_process";
import { mkdtempSync, mkdirSync, readFileSync, rmSync, existsSync } from "node:fs";
import { createServer } from "node:net";
import { tmpdir } from "node:os";
import { join, dirname, resolve } from "node:path";
import { fileURLToPath } from "node:url";
import { chromium } from "playwright-core";

const here = dirname(fileURLToPath(import.meta.url));
const root = resolve(here, "../..");
const bin = process.env.STICKSLIP_BIN || join(root, process.env.CARGO_TARGET_DIR || "target", "debug", "stickslip");
const browserPath = process.env.CHROMIUM || "/usr/bin/chromium";
const shots = join(here, "screenshots");
const examples = join(root, "examples");

let server, browser, base, token, tmp;

const freePort = () =>
  new Promise((ok, fail) => {
    const s = createServer();
    s.listen(0, "127.0.0.1", () => {
      const { port } = s.address();
      s.close(() => ok(port));
    });
    s.on("error", fail);
  });

async function waitHealthy(url, ms) {
  const until = Date.now() + ms;
  for (;;) {
    try {
      if ((await fetch(url)).ok) return;
    } catch {}
    if (Date.now() > until) throw new Error(`${url} not healthy within ${ms} ms`);
    await new Promise((r) => setTimeout(r, 100));
  }
}

before(async () => {
  assert.ok(existsSync(bin), `no stickslip binary at ${bin} (build it or set STICKSLIP_BIN)`);
  assert.ok(existsSync(browserPath), `no Chromium at ${browserPath} (apt-get install chromium)`);
  tmp = mkdtempSync(join(tmpdir(), "stickslip-browser-"));
  mkdirSync(shots, { recursive: true });
  const db = `sqlite://${join(tmp, "db.sqlite")}`;
  const out = execFileSync(bin, ["token", "create", "--lab", "browser-lab", "--database-url", db], { encoding: "utf8" });
  token = out.trim().split("\n").pop().trim();
  const port = await freePort();
  base = `http://127.0.0.1:${port}`;
  server = spawn(bin, ["serve", "--bind", `127.0.0.1:${port}`, "--database-url", db, "--workers", "1", "--log-format", "text"], {
    stdio: ["ignore", "ignore", "inherit"],
  });
  await waitHealthy(`${base}/healthz`, 20000);
  browser = await chromium.launch({ executablePath: browserPath, args: ["--no-sandbox"] });
});

after(async () => {
  await browser?.close();
  server?.kill("SIGTERM");
  if (tmp) rmSync(tmp, { recursive: true, force: true });
});

const shot = (page, name) => page.screenshot({ path: join(shots, `${name}.png`), fullPage: true });

// A file dropped on the drop zone, as a drag from the desktop does.
async function dropFile(page, selector, name, text) {
  const dt = await page.evaluateHandle(
    ([name, text]) => {
      const dt = new DataTransfer();
      dt.items.add(new File([text], name, { type: "text/csv" }));
      return dt;
    },
    [name, text],
  );
  await page.dispatchEvent(selector, "dragover", { dataTransfer: dt });
  await page.dispatchEvent(selector, "drop", { dataTransfer: dt });
}

test("the page runs under its own Content-Security-Policy", async () => {
  const page = await browser.newPage();
  const errors = [];
  page.on("console", (m) => m.type() === "error" && errors.push(m.text()));
  page.on("pageerror", (e) => errors.push(String(e)));
  await page.goto(`${base}/`);
  await page.fill("#token", token);
  await page.click("#token-form button[type=submit]");
  await page.waitForSelector("#app:not([hidden])");
  assert.deepEqual(errors, []);
  await page.close();
});

test("a lab engineer identifies a rig's friction from the page", { timeout: 240000 }, async () => {
  // Playwright's waiting evaluates in the page, which the page's CSP
  // forbids (no 'unsafe-eval'); the test above checks the page under it.
  const context = await browser.newContext({ viewport: { width: 1366, height: 800 }, bypassCSP: true });
  const page = await context.newPage();
  const errors = [];
  page.on("pageerror", (e) => errors.push(String(e)));
  // The refused token and the broken upload answer 401 and 422 on purpose.
  page.on("console", (m) => m.type() === "error" && !m.text().startsWith("Failed to load resource") && errors.push(m.text()));
  await page.goto(`${base}/`);
  await shot(page, "01-token");

  // A wrong token is refused in words.
  await page.fill("#token", "not-a-token");
  await page.click("#token-form button[type=submit]");
  await page.waitForSelector("#status.bad");
  assert.match(await page.textContent("#status"), /not valid/);
  errors.length = 0; // the 401 in the console is the point of that step

  await page.fill("#token", token);
  await page.click("#token-form button[type=submit]");
  await page.waitForSelector("#app:not([hidden])");
  await shot(page, "02-no-rigs");

  // A rig, with Table 4.10's defaults as the form has them.
  await page.fill("#rig-form input[name=name]", "cart-1");
  await page.click("#rig-form button[type=submit]");
  await page.waitForSelector("#rig-view:not([hidden])");
  assert.equal(await page.textContent("#rig-name"), "cart-1");

  // A broken table first: the error names the line and column, and the
  // page marks the cell.
  const table = readFileSync(join(examples, "table-3-1.csv"), "utf8");
  const broken = table.replace(/\n12,[^\n]*/, "\n12,-0.15,oops");
  await dropFile(page, "#drop", "broken.csv", broken);
  await page.waitForSelector("#upload-btn:not([disabled])");
  await page.click("#upload-btn");
  await page.waitForSelector("#upload-errors td.cell-at-fault");
  assert.equal(await page.textContent("#upload-errors td.cell-at-fault"), "oops");
  assert.match(await page.textContent("#upload-errors"), /line 4, column “x_high”/);
  await shot(page, "03-upload-error");

  // Table 3.1, dropped: its levels' figure appears.
  await dropFile(page, "#drop", "table-3-1.csv", table);
  await page.click("#upload-btn");
  await page.waitForFunction(() => {
    const img = document.querySelector("#limits-img");
    return img && img.complete && img.naturalWidth > 0 && !document.querySelector("#limits-figure").hidden;
  });
  assert.match(await page.textContent("#status"), /Fs\+ 1\.74\d N/);
  assert.equal(await page.locator("#upload-errors").textContent(), "");

  // The example trace, chosen with the file picker (the rig's defaults are
  // its metadata: it was logged mid-cycle).
  await page.setInputFiles("#file", join(examples, "trace-rig-8hz.csv"));
  await page.waitForFunction(() => document.querySelector("input[name=kind][value=traces]").checked);
  await page.click("#upload-btn");
  await page.waitForFunction(() => /Trace uploaded/.test(document.querySelector("#status").textContent));
  await shot(page, "04-uploads");

  // A fit, watched live over the event stream.
  assert.notEqual(await page.inputValue("#fit-trace"), "");
  assert.notEqual(await page.inputValue("#fit-limits"), "");
  const t0 = Date.now();
  await page.click("#fit-form button[type=submit]");
  await page.waitForSelector("#live:not([hidden])");
  await page.waitForFunction(() => ["running", "succeeded"].includes(document.querySelector("#live-status").textContent));
  await shot(page, "05-fit-live");
  await page.waitForFunction(
    () => ["succeeded", "failed", "cancelled"].includes(document.querySelector("#live-status").textContent),
    null,
    { timeout: 180000 },
  );
  assert.equal(await page.textContent("#live-status"), "succeeded", await page.textContent("#live-text"));
  const fitSeconds = (Date.now() - t0) / 1000;
  assert.ok(Number(await page.getAttribute("#live-progress", "value")) > 0);
  await page.waitForSelector("#model-list tr button");
  assert.equal(await page.locator("#drift svg .series").count(), 4);
  await shot(page, "06-fit-done");

  // The report, with every figure drawn.
  await page.click("#open-report");
  await page.waitForSelector("#report-dialog[open]");
  const frame = page.frameLocator("#report-frame");
  await frame.locator("#plot-verification svg").waitFor();
  const expected = {
    trace: ["measured x", "model, simulated per slip", "stick (at rest)"],
    friction: ["model slipping force", "sticking limit Fs+", "measured slips"],
    "static-levels": ["Fs+ per row", "Fs- bound", "trend against position"],
    "iteration-map": ["identity x_i+1 = x_i", "quadratic fit", "fixed point"],
    verification: ["PD alone", "PID", "PD + compensation"],
  };
  for (const [name, labels] of Object.entries(expected)) {
    const svg = frame.locator(`#plot-${name} svg`);
    assert.equal(await svg.count(), 1, name);
    const box = await svg.boundingBox();
    assert.ok(box && box.width > 300 && box.height > 200, `${name} is drawn (${JSON.stringify(box)})`);
    assert.ok((await svg.locator("polyline, circle, polygon").count()) > 0, `${name} has series`);
    const text = await svg.textContent();
    for (const l of labels) assert.ok(text.includes(l), `${name} lacks “${l}”`);
  }
  assert.match(await frame.locator("#inputs").textContent(), /[0-9a-f]{64}/);
  await page.screenshot({ path: join(shots, "07-report.png") });
  for (const name of Object.keys(expected)) {
    await frame.locator(`#plot-${name}`).screenshot({ path: join(shots, `08-report-${name}.png`) });
  }
  await page.click("#report-close");

  assert.deepEqual(errors, [], "no script errors");
  console.log(`fit in the page: ${fitSeconds.toFixed(1)} s`);
});
