// The report as a person meets it, in Debian's headless Chromium driven by playwright-core:
// each seed scenario's report.html, written by `sidestep run`, opens from the file system
// with no console error and no network request, draws the 3D replay (pixels not blank),
// moves the drone with the slider to the logged position, plots one point per step (and
// one per GNSS fix), opens in under 2 s and stays under 5 MB; index.html links them all.
// Screenshots are kept in $SIDESTEP_ARTIFACT_DIR.
//
// Run by ctest (tests/CMakeLists.txt) as:
//   node --test tests/viewer/report.test.mjs
// with SIDESTEP_BINARY, SIDESTEP_NODE_MODULES, SIDESTEP_ARTIFACT_DIR set.
import { after, before, describe, test } from 'node:test';
import assert from 'node:assert/strict';
import { execFileSync, spawnSync } from 'node:child_process';
import { existsSync, mkdirSync, readFileSync, rmSync, statSync, writeFileSync } from 'node:fs';
import { createRequire } from 'node:module';
import path from 'node:path';
import { fileURLToPath, pathToFileURL } from 'node:url';

function required(name) {
  const value = process.env[name];
  if (!value) throw new Error(`${name} is not set (ctest sets it; see tests/CMakeLists.txt)`);
  return value;
}

const binary = required('SIDESTEP_BINARY');
const nodeModules = required('SIDESTEP_NODE_MODULES');
const artifacts = required('SIDESTEP_ARTIFACT_DIR');
const chromiumPath = process.env.SIDESTEP_CHROMIUM || '/usr/bin/chromium';
const { chromium } = createRequire(path.join(nodeModules, 'noop.js'))('playwright-core');

const SEEDS = ['linear-free', 'nonlinear-free', 'static-obstacle', 'dynamic-obstacle'];
const MAX_BYTES = 5 * 1024 * 1024;
const MAX_OPEN_MS = 2000;
const runsDir = path.join(artifacts, 'runs');
const scenariosDir = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '..', '..', 'scenarios');

function readCsv(file) {
  const lines = readFileSync(file, 'utf8').split('\n').filter((l) => l.length > 0);
  const header = lines[0].split(',');
  const rows = lines.slice(1).map((l) => l.split(','));
  const col = (name) => {
    const i = header.indexOf(name);
    assert.ok(i >= 0, `${file} has no column ${name}`);
    return rows.map((r) => r[i]);
  };
  return { header, rows, col };
}

let browser;
before(() => {
  rmSync(runsDir, { recursive: true, force: true });
  mkdirSync(artifacts, { recursive: true });
  // The seed scenarios, as a user's first `sidestep run` writes them.
  execFileSync(binary, ['run', '--quiet', '--out', runsDir], { stdio: ['ignore', 'inherit', 'inherit'] });
});
before(async () => {
  assert.ok(existsSync(chromiumPath), `no browser at ${chromiumPath} (scripts/bootstrap installs Debian's chromium)`);
  browser = await chromium.launch({ executablePath: chromiumPath, headless: true });
});
after(async () => {
  if (browser) await browser.close();
});

/** Opens a page and records everything that went wrong on it. */
async function open(file) {
  const page = await browser.newPage({ viewport: { width: 1400, height: 1000 } });
  const problems = [];
  page.on('console', (message) => {
    if (message.type() === 'error') problems.push(`console error: ${message.text()}`);
  });
  page.on('pageerror', (error) => problems.push(`page error: ${error.message}`));
  page.on('request', (request) => {
    const url = request.url();
    if (!url.startsWith('file:') && !url.startsWith('data:') && !url.startsWith('blob:')) {
      problems.push(`network request: ${url}`);
    }
  });
  await page.goto(pathToFileURL(file).href);
  await page.waitForFunction(() => window.sidestep && window.sidestep.ready, null, { timeout: 15000 });
  return { page, problems };
}

// The replay's canvas, read back: the share of pixels that differ from the clear colour,
// the number of distinct colours, and a small fingerprint to compare two frames.
async function canvasPixels(page) {
  return page.evaluate(() => {
    const source = document.querySelector('#view3d canvas');
    const copy = document.createElement('canvas');
    copy.width = source.width;
    copy.height = source.height;
    const g = copy.getContext('2d');
    g.drawImage(source, 0, 0);
    const { data } = g.getImageData(0, 0, copy.width, copy.height);
    const clear = [0xf6, 0xf8, 0xfa];
    let drawn = 0;
    const colours = new Set();
    let hash = 0;
    for (let i = 0; i < data.length; i += 4) {
      const differs = Math.abs(data[i] - clear[0]) + Math.abs(data[i + 1] - clear[1]) + Math.abs(data[i + 2] - clear[2]) > 24;
      if (differs) drawn++;
      if (i % 64 === 0) colours.add((data[i] << 16) | (data[i + 1] << 8) | data[i + 2]);
      hash = (hash * 31 + data[i] + 7 * data[i + 1] + 13 * data[i + 2]) >>> 0;
    }
    return { share: drawn / (data.length / 4), colours: colours.size, hash, width: copy.width, height: copy.height };
  });
}

describe('report.html of each seed scenario', () => {
  for (const name of SEEDS) {
    test(name, async () => {
      const dir = path.join(runsDir, name);
      const file = path.join(dir, 'report.html');
      assert.ok(existsSync(file), `sidestep run wrote no ${file}`);
      const summary = JSON.parse(readFileSync(path.join(dir, 'summary.json'), 'utf8'));
      const scenario = JSON.parse(readFileSync(path.join(dir, 'scenario.json'), 'utf8'));
      const csv = readCsv(path.join(dir, 'trajectory.csv'));
      const K = summary.steps;
      assert.equal(csv.rows.length, K);

      const bytes = statSync(file).size;
      assert.ok(bytes < MAX_BYTES, `${file} is ${bytes} bytes, over 5 MB`);

      const { page, problems } = await open(file);
      try {
        // Opens quickly: from navigation start to the first complete draw.
        const openMs = await page.evaluate(() => window.sidestep.readyAt);
        console.log(`${name}: ${(bytes / 1e6).toFixed(2)} MB, ready ${openMs.toFixed(0)} ms after navigation start`);
        assert.ok(openMs < MAX_OPEN_MS, `${name} took ${openMs} ms to open`);

        // The outcome is called out in words a new user reads first.
        const badges = await page.locator('header .badges').innerText();
        assert.match(badges, summary.reached ? /Reached the target/ : /not reach|Left the target/);
        if (scenario.obstacles.length > 0) assert.match(badges, summary.collision ? /Collision/ : /No collision/);

        // The summary table counts the steps of each status word, as trajectory.csv has them,
        // and the fallbacks as summary.json does.
        const cells = await page.locator('table.summary-table tr').evaluateAll((rows) =>
          Object.fromEntries(rows.filter((r) => r.cells.length === 2).map((r) => [r.cells[0].textContent, r.cells[1].textContent])));
        const counts = {};
        for (const word of csv.col('status')) counts[word] = (counts[word] || 0) + 1;
        const shown = Object.fromEntries(Object.entries(cells).filter(([label]) => label.startsWith('status '))
          .map(([label, n]) => [label.slice('status '.length), Number(n)]));
        assert.deepEqual(shown, counts, JSON.stringify(cells));
        if (summary.fallbacks) {
          assert.equal(cells['fallbacks shifted / braking'], `${summary.fallbacks.shifted_plan} / ${summary.fallbacks.braking}`);
          assert.equal(cells['time limit hits'], String(summary.time_limit_hits));
        }

        // The legend names what the scene draws, and only that.
        const legendText = await page.locator('.legend').innerText();
        const rejectedFixes = csv.header.includes('gnss_accepted') && csv.col('gnss_accepted').some((v) => v === '0');
        assert.equal(/GNSS fix rejected/.test(legendText), rejectedFixes, legendText);
        assert.equal(/safety shell/.test(legendText), scenario.obstacles.length > 0 && scenario.safety_margin > 0, legendText);
        assert.match(legendText, scenario.controller.type === 'nmpc' ? /NMPC predicted horizon/ : /linear MPC predicted horizon/);

        // The 3D replay is drawn.
        assert.equal(await page.evaluate(() => window.sidestep.webgl), true, 'no WebGL replay');
        const first = await canvasPixels(page);
        assert.ok(first.width > 300 && first.height > 200, `canvas ${first.width}x${first.height}`);
        assert.ok(first.share > 0.01, `only ${(first.share * 100).toFixed(1)} % of the canvas is drawn`);
        assert.ok(first.colours > 30, `only ${first.colours} colours on the canvas`);

        // The plots: one point per step; one per GNSS fix; one clearance line per sphere.
        const plots = await page.evaluate(() => window.sidestep.plots());
        const byId = Object.fromEntries(plots.map((p) => [p.id, p]));
        for (const plot of plots) assert.equal(plot.points, K, `${plot.id} has ${plot.points} points, not ${K}`);
        for (const id of ['position-x', 'position-y', 'position-z', 'velocity', 'input-1', 'input-2', 'input-3', 'solve-time']) {
          assert.ok(byId[id], `no ${id} plot`);
        }
        assert.equal(byId['position-x'].series[0].points, K);
        for (const [a, column] of ['px', 'py', 'pz'].entries()) {
          const truth = csv.col(column).map(Number);
          const { yRange } = byId[`position-${'xyz'[a]}`];
          assert.ok(yRange[0] <= Math.min(...truth) && yRange[1] >= Math.max(...truth), `${column}: range ${yRange}`);
        }
        assert.equal(byId['solve-time'].series[0].points, K);
        const fixes = csv.col('gnss_px').filter((v) => v !== '').length;
        if (scenario.estimator.type === 'ekf') {
          assert.ok(fixes > 0);
          const gnssSeries = byId['position-x'].series.find((s) => s.label === 'GNSS fix');
          assert.equal(gnssSeries.points, fixes);
          const band = byId['position-x'].series.find((s) => s.label === '+3σ');
          assert.equal(band.points, K, 'the 3-sigma band covers every step');
          const nis = byId.nis.series;
          assert.equal(nis[0].points + nis[1].points, csv.col('nis').filter((v) => v !== '').length);
          assert.equal(byId.innovation.series[0].points, fixes);
        } else {
          assert.equal(byId.nis, undefined);
          assert.equal(byId['position-x'].series.length, 1, 'truth only, without an estimator');
        }
        if (scenario.obstacles.length > 0) {
          const clearance = byId.clearance.series.filter((s) => s.label.startsWith('obstacle'));
          assert.equal(clearance.length, scenario.obstacles.length);
          // Its minimum is summary.json's min_clearance (computed in C++ from the same log).
          const minimum = Math.min(...clearance.map((s) => s.min));
          assert.ok(Math.abs(minimum - summary.min_clearance) < 1e-9, `plotted ${minimum}, summary ${summary.min_clearance}`);
        } else {
          assert.equal(byId.clearance, undefined);
        }

        // The slider moves the drone to the logged position, and the plots' time markers.
        const slider = page.locator('#time-slider');
        await slider.focus();
        await page.keyboard.press('End');
        assert.equal(await page.evaluate(() => window.sidestep.step), K - 1);
        const last = csv.rows[K - 1];
        const px = csv.header.indexOf('px');
        const drone = await page.evaluate(() => window.sidestep.drone());
        assert.ok(Math.abs(drone.x - Number(last[px])) < 1e-6 && Math.abs(drone.y - Number(last[px + 1])) < 1e-6 &&
          Math.abs(drone.z - Number(last[px + 2])) < 1e-6, `drone at ${JSON.stringify(drone)}, log says ${last.slice(px, px + 3)}`);
        const end = await canvasPixels(page);
        assert.notEqual(end.hash, first.hash, 'the picture did not change when the slider moved');
        const markers = await page.evaluate(() => window.sidestep.plots().map((p) => p.markerX));
        assert.ok(markers.every((x, i) => x > plots[i].markerX + 50), 'the plots\' time markers did not move right');
        await page.keyboard.press('Home');
        for (let i = 0; i < 10; i++) await page.keyboard.press('ArrowRight');
        assert.equal(await page.evaluate(() => window.sidestep.step), 10);
        const tenth = await page.evaluate(() => window.sidestep.drone());
        const row = csv.rows[10];
        assert.ok(Math.abs(tenth.y - Number(row[px + 1])) < 1e-6);

        // Play advances the time by itself.
        await page.locator('#play').click();
        await page.waitForFunction(() => window.sidestep.step > 12, null, { timeout: 5000 });
        await page.locator('#play').click();

        // A picture for whoever reads the CI log, mid-flight.
        await page.evaluate((k) => window.sidestep.setStep(k), Math.floor(K / 4));
        await page.screenshot({ path: path.join(artifacts, `${name}.png`), fullPage: true });
        assert.deepEqual(problems, []);
      } finally {
        await page.close();
      }
    });
  }
});

test('index.html lists every run with a working link to its report', async () => {
  const file = path.join(runsDir, 'index.html');
  assert.ok(existsSync(file));
  const { page, problems } = await open(file);
  try {
    const rows = page.locator('table.index-table tbody tr');
    assert.equal(await rows.count(), SEEDS.length);
    const links = await page.locator('table.index-table tbody a').evaluateAll((as) => as.map((a) => a.href));
    assert.equal(links.length, SEEDS.length);
    for (const [i, href] of links.entries()) {
      assert.ok(existsSync(new URL(href)), `${href} does not exist`);
      assert.ok(href.endsWith(`${SEEDS[i]}/report.html`));
    }
    const drawn = await page.locator('canvas.top-view').count();
    assert.equal(drawn, SEEDS.length);
    await page.screenshot({ path: path.join(artifacts, 'index.png'), fullPage: true });
    assert.deepEqual(problems, []);
  } finally {
    await page.close();
  }
});

// A run that diverges (the seed's static case at dt = 10 s, where the Euler attitude
// prediction is unstable), flown into a folder whose name holds "#" and "%": the report shows
// summary.json's warnings in full (it showed none, under green badges), stepping through every
// step logs no error (a plan of NaN made three.js log one per frame, and a NIS of 2.7e-26
// made the log-scale NIS chart throw), and the index's link to it opens (the raw "#" made the
// rest of the path a fragment).
test('a diverged run in an odd folder: warnings shown, no error at any step, a working index link', async () => {
  const source = readFileSync(path.join(scenariosDir, 'static-obstacle.yaml'), 'utf8');
  const text = source.replace(/^name: .*$/m, 'name: diverged').replace(/^dt: .*$/m, 'dt: 10.0')
    .replace(/^duration: .*$/m, 'duration: 3000.0');
  assert.match(text, /^dt: 10\.0$/m);
  const odd = path.join(artifacts, 'odd dir #1 %41');
  rmSync(odd, { recursive: true, force: true });
  mkdirSync(odd, { recursive: true });
  const file = path.join(odd, 'diverged.yaml');
  writeFileSync(file, text);
  const flown = spawnSync(binary, ['run', '--quiet', '--out', odd, file], { encoding: 'utf8' });
  assert.ok(flown.status === 0 || flown.status === 1, `sidestep run exited ${flown.status}: ${flown.stderr}`);
  const dir = path.join(odd, 'diverged');
  const summary = JSON.parse(readFileSync(path.join(dir, 'summary.json'), 'utf8'));
  assert.ok(summary.warnings.some((w) => w.startsWith('dt:')), JSON.stringify(summary.warnings));
  assert.ok(summary.warnings.some((w) => w.includes('not finite')), JSON.stringify(summary.warnings));
  // The controller no longer records a plan of NaN here (the filter keeps a finite estimate
  // through an overflowing prediction), but a diverged solve still can: from step 7 on, the
  // plan is made NaN by hand and the report rebuilt from the folder, as `sidestep report` does.
  // Likewise the filter's figures, which the filter now keeps finite (it restarts from a fix
  // once its covariance loses its meaning) but a diverged filter still gives: a 3-sigma band of
  // 1e15 m at steps 3-6, an estimate of NaN over the last 40 steps, a NIS of 1e-26.
  const trajectoryFile = path.join(dir, 'trajectory.csv');
  const [trajectoryHeader, ...trajectoryRows] = readFileSync(trajectoryFile, 'utf8').trimEnd().split('\n');
  const columns = trajectoryHeader.split(',');
  const doctored = trajectoryRows.map((line, k) => {
    const row = line.split(',');
    for (const axis of ['x', 'y', 'z']) {
      if (k >= 3 && k <= 6) row[columns.indexOf(`est_std_p${axis}`)] = '1e15';
      if (k >= trajectoryRows.length - 40) {
        row[columns.indexOf(`est_p${axis}`)] = 'nan';
        row[columns.indexOf(`est_std_p${axis}`)] = 'nan';
      }
    }
    if (k === 1) row[columns.indexOf('nis')] = '1e-26';
    return row.join(',');
  });
  writeFileSync(trajectoryFile, `${[trajectoryHeader, ...doctored].join('\n')}\n`);
  // And a largest constraint violation that is not a number (summary.json's null), which
  // the summary table once called toExponential on and the page never finished drawing.
  writeFileSync(path.join(dir, 'summary.json'), `${JSON.stringify({ ...summary, max_constraint_violation: null }, null, 2)}\n`);
  const horizonFile = path.join(dir, 'horizon.csv');
  const [header, ...planRows] = readFileSync(horizonFile, 'utf8').trimEnd().split('\n');
  assert.ok(planRows.length > 8, `${planRows.length} plan rows`);
  const nanPlans = planRows.map((row, k) => (k < 7 ? row : row.split(',').map((v, i) => (i === 0 ? v : 'nan')).join(',')));
  writeFileSync(horizonFile, `${[header, ...nanPlans].join('\n')}\n`);
  execFileSync(binary, ['report', dir], { stdio: ['ignore', 'ignore', 'inherit'] });
  const nis = readCsv(path.join(dir, 'trajectory.csv')).col('nis').filter((v) => v !== '').map(Number);
  assert.ok(Math.min(...nis) < 1e-20, `the case no longer has a tiny NIS (min ${Math.min(...nis)})`);

  const { page, problems } = await open(path.join(dir, 'report.html'));
  try {
    const shown = await page.locator('#warnings li').allInnerTexts();
    assert.deepEqual(shown, summary.warnings.map((w) => `warning: ${w}`));
    assert.match(await page.locator('header .badges').innerText(), new RegExp(`⚠ ${summary.warnings.length} warnings`));
    const K = summary.steps;
    await page.evaluate((steps) => { for (let k = 0; k < steps; k++) window.sidestep.setStep(k); }, K);
    const plots = await page.evaluate(() => window.sidestep.plots());
    const nisPlot = plots.find((p) => p.id === 'nis');
    assert.ok(nisPlot && nisPlot.points === K, 'no NIS plot');
    // The diverged filter's 3-sigma band (up to ~1e15 m) does not set the position charts'
    // range: the truth, the estimate and the fixes do, and the band shows as far as one span
    // of them beyond.
    const trajectory = readCsv(path.join(dir, 'trajectory.csv'));
    for (const axis of ['x', 'y', 'z']) {
      const values = [`p${axis}`, `est_p${axis}`, `gnss_p${axis}`].flatMap((c) => trajectory.col(c))
        .filter((v) => v !== '').map(Number).filter(Number.isFinite);
      const lo = Math.min(...values), hi = Math.max(...values), span = Math.max(hi - lo, 1);
      const band = trajectory.col(`est_std_p${axis}`).filter((v) => v !== '').map(Number).filter(Number.isFinite);
      assert.ok(Math.max(...band) > 100 * span, `the band is no longer wide (${Math.max(...band)} m against ${span} m)`);
      const { yRange } = plots.find((p) => p.id === `position-${axis}`);
      assert.ok(yRange[0] <= lo && yRange[1] >= hi, `position-${axis} range ${yRange} leaves out ${lo}..${hi}`);
      assert.ok(yRange[1] - yRange[0] <= 3.5 * span, `position-${axis} range ${yRange} for values ${lo}..${hi}`);
    }
    await page.screenshot({ path: path.join(artifacts, 'diverged.png'), fullPage: true });
    assert.deepEqual(problems, []);
  } finally {
    await page.close();
  }

  const index = path.join(artifacts, 'odd-index.html');
  execFileSync(binary, ['report', dir, '--index', index], { stdio: ['ignore', 'ignore', 'inherit'] });
  const opened = await open(index);
  try {
    const links = await opened.page.locator('table.index-table tbody a').evaluateAll((as) => as.map((a) => a.href));
    assert.equal(links.length, 1);
    assert.ok(existsSync(new URL(links[0])), `${links[0]} does not exist`);
    assert.equal(fileURLToPath(links[0]), path.join(dir, 'report.html'));
    const badge = await opened.page.locator('table.index-table tbody .badge.warn').innerText();
    assert.equal(badge, `⚠ ${summary.warnings.length}`);
    assert.deepEqual(opened.problems, []);
  } finally {
    await opened.page.close();
  }
});
