// index.html: one row per run with its outcome and figures, a link to its report, and a
// top view (x-y) of its path among the spheres, so several runs compare at a glance.
import { fmt } from './data.js';
import { COLORS } from './scene.js';
import { el } from './dom.js';

function topView(entry, width = 180, height = 130) {
  const canvas = el('canvas', { width: String(width * 2), height: String(height * 2), class: 'top-view' });
  canvas.style.width = `${width}px`;
  canvas.style.height = `${height}px`;
  const g = canvas.getContext('2d');
  g.scale(2, 2);
  const s = entry.scenario;
  const path = entry.path;
  // A diverged run's points are null (NaN in trajectory.csv): left out, not drawn at 0.
  const finite = (p) => Number.isFinite(p[0]) && Number.isFinite(p[1]);
  const drawn = path.filter(finite);
  const xs = drawn.map((p) => p[0]), ys = drawn.map((p) => p[1]);
  xs.push(s.target.position[0]); ys.push(s.target.position[1]);
  for (const o of s.obstacles) {
    xs.push(o.center[0] - o.radius, o.center[0] + o.radius);
    ys.push(o.center[1] - o.radius, o.center[1] + o.radius);
  }
  const minX = Math.min(...xs), maxX = Math.max(...xs), minY = Math.min(...ys), maxY = Math.max(...ys);
  const scale = Math.min((width - 16) / Math.max(maxX - minX, 1e-6), (height - 16) / Math.max(maxY - minY, 1e-6));
  const X = (x) => 8 + (x - minX) * scale + ((width - 16) - (maxX - minX) * scale) / 2;
  const Y = (y) => height - 8 - (y - minY) * scale - ((height - 16) - (maxY - minY) * scale) / 2;
  g.fillStyle = '#f6f8fa';
  g.fillRect(0, 0, width, height);
  for (const o of s.obstacles) {
    g.beginPath();
    g.arc(X(o.center[0]), Y(o.center[1]), (o.radius + s.safety_margin) * scale, 0, 2 * Math.PI);
    g.fillStyle = 'rgba(255,129,130,0.25)';
    g.fill();
    g.beginPath();
    g.arc(X(o.center[0]), Y(o.center[1]), o.radius * scale, 0, 2 * Math.PI);
    g.fillStyle = 'rgba(207,34,46,0.75)';
    g.fill();
    if (o.velocity.some((v) => v !== 0)) {  // where it heads: its centre 2 s later
      g.beginPath();
      g.moveTo(X(o.center[0]), Y(o.center[1]));
      g.lineTo(X(o.center[0] + 2 * o.velocity[0]), Y(o.center[1] + 2 * o.velocity[1]));
      g.strokeStyle = COLORS.obstacle;
      g.stroke();
    }
  }
  g.beginPath();
  let pen = false;  // a gap of non-finite points starts a new stretch
  for (const p of path) {
    if (!finite(p)) { pen = false; continue; }
    if (pen) g.lineTo(X(p[0]), Y(p[1])); else g.moveTo(X(p[0]), Y(p[1]));
    pen = true;
  }
  g.strokeStyle = COLORS.travelled;
  g.lineWidth = 1.5;
  g.stroke();
  g.beginPath();
  g.arc(X(s.target.position[0]), Y(s.target.position[1]), 3.5, 0, 2 * Math.PI);
  g.fillStyle = COLORS.target;
  g.fill();
  return canvas;
}

/** A relative path as a URL: each segment percent-encoded, so that a folder named
 *  "runs #1" or "50%" is not read as a fragment or an escape. */
function encodedHref(relative) {
  return relative.split('/').map((segment) => (segment === '..' || segment === '.' ? segment : encodeURIComponent(segment))).join('/');
}

export function renderIndex(root, data) {
  document.title = `sidestep · ${data.runs.length} runs`;
  const good = data.runs.filter((r) => r.summary.reached && !r.summary.collision).length;
  root.append(el('header', { class: 'top' },
    el('div', { class: 'title' }, el('h1', {}, el('span', { class: 'brand', text: 'sidestep' }), ` ${data.runs.length} runs`),
      el('p', { class: 'lede', text: `${good} of ${data.runs.length} reached the target without a collision. Click a scenario for its replay and plots.` }))));

  const head = ['scenario', 'top view (x-y)', 'reached', 't target [s]', 'final err [m]', 'min clearance [m]',
    'collision', 'path / shortest [m]', 'solve med / p99 [ms]', 'deadline misses', 'est. RMSE [m]'];
  const table = el('table', { class: 'index-table' }, el('thead', {}, el('tr', {}, ...head.map((h) => el('th', { text: h })))));
  const body = el('tbody');
  for (const entry of data.runs) {
    const s = entry.summary;
    const ok = (flag) => el('span', { class: `badge ${flag ? 'good' : 'bad'}`, text: flag ? 'yes' : 'NO' });
    const warnings = s.warnings || [];
    body.append(el('tr', { 'data-run': entry.scenario.name },
      el('td', {}, el('a', { href: encodedHref(entry.href), text: entry.scenario.name }),
        warnings.length ? el('span', { class: 'badge warn', text: `⚠ ${warnings.length}`, title: warnings.join('\n') }) : '',
        el('div', { class: 'small', text: entry.scenario.description || '' })),
      el('td', {}, topView(entry)),
      el('td', {}, ok(s.reached)),
      el('td', { class: 'num', text: fmt(s.time_to_target, 2) }),
      el('td', { class: 'num', text: fmt(s.final_position_error, 3) }),
      el('td', { class: 'num', text: fmt(s.min_clearance, 3) }),
      el('td', {}, el('span', { class: `badge ${s.collision ? 'bad' : 'good'}`, text: s.collision ? 'YES' : 'no' })),
      el('td', { class: 'num', text: `${fmt(s.path_length, 2)} / ${fmt(s.shortest_path_length, 2)}` }),
      el('td', { class: 'num', text: `${fmt(s.solve_time_ms.median, 3)} / ${fmt(s.solve_time_ms.p99, 3)}` }),
      el('td', { class: 'num', text: String(s.deadline_misses) }),
      el('td', { class: 'num', text: s.estimation ? fmt(s.estimation.position_rmse, 3) : '–' })));
  }
  table.append(body);
  root.append(el('main', { class: 'index' }, table));
  window.sidestep = { kind: 'index', runs: data.runs.length, ready: true, readyAt: performance.now() };
}
