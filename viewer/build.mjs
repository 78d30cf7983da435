// Bundles the report viewer: src/main.js (three.js, uPlot, our code) and its CSS into one
// IIFE script and one style sheet, which the C++ CLI inlines into every report.html.
//
//   node build.mjs --node-modules DIR --outdir DIR
//
// DIR/node_modules is where `npm ci` installed package-lock.json (the build keeps it in the
// build tree, so the source tree stays clean and two build trees never share one).
import { createRequire } from 'node:module';
import { mkdirSync, renameSync, writeFileSync } from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const here = path.dirname(fileURLToPath(import.meta.url));

function argument(name, fallback) {
  const i = process.argv.indexOf(name);
  if (i >= 0 && i + 1 < process.argv.length) return path.resolve(process.argv[i + 1]);
  return fallback;
}

const nodeModules = argument('--node-modules', path.join(here, 'node_modules'));
const outdir = argument('--outdir', path.join(here, 'dist'));
const require = createRequire(path.join(nodeModules, 'noop.js'));
const esbuild = require('esbuild');

const result = await esbuild.build({
  entryPoints: { report: path.join(here, 'src', 'main.js') },
  bundle: true,
  format: 'iife',
  minify: true,
  target: ['es2020'],
  legalComments: 'none',
  nodePaths: [nodeModules],
  write: false,
  outdir,
  logLevel: 'warning',
});

// Write beside, then rename: a build stopped half-way leaves no half bundle for the CLI.
mkdirSync(outdir, { recursive: true });
for (const file of result.outputFiles) {
  const temp = `${file.path}.partial`;
  writeFileSync(temp, file.contents);
  renameSync(temp, file.path);
  console.log(`viewer: ${path.relative(process.cwd(), file.path)} ${(file.contents.length / 1024).toFixed(0)} KiB`);
}
