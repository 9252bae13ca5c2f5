// node check.mjs IN.glb OUT.png [--self-test] [--require-attribute=NAME ...]
//
// Loads IN.glb with three.js's GLTFLoader in headless Chromium (Debian's `chromium`, SwiftShader WebGL,
// driven by playwright-core) and checks what three.js made of it against the GLB's own JSON:
//   - meshes named body, cloth and hair exist, and three.js has exactly the file's primitives;
//   - each primitive's vertex count, triangle count and attribute set equal the file's accessors;
//   - every layer has POSITION, NORMAL and COLOR_0, or, when baked, TEXCOORD_0 and TANGENT and a base colour
//     texture instead of COLOR_0; face overlays (iris: alpha mask, brow/lash: alpha blend) have UVs, a texture
//     and the alpha mode three.js applied;
//   - the front view was drawn (triangles submitted, the character covers part of the picture, lit).
// Saves a screenshot (front and three-quarter views) to OUT.png. Exits 1 with one line per failure.
// --require-attribute=NAME adds NAME (e.g. TEXCOORD_0 for a GLB made with --texture-size) to the attributes
// every mesh must have.
// --require-face requires the body's iris and brow/lash overlay primitives (the default `generate`).
// --self-test also loads broken copies of IN.glb (a layer renamed, its COLOR_0 or TEXCOORD_0 dropped, the file
// truncated, with --require-face the brow/lash overlay dropped) and
// fails unless each one is refused with the expected message, so the check itself is shown to catch them.
// Files are served from 127.0.0.1 only (this folder's page and node_modules/three); nothing comes from outside.
import { chromium } from 'playwright-core';
import fs from 'node:fs';
import http from 'node:http';
import path from 'node:path';

const REQUIRED_MESHES = ['body', 'cloth', 'hair'];
const REQUIRED_ATTRIBUTES = ['POSITION', 'NORMAL', 'COLOR_0'];
const KNOWN_ATTRIBUTES = ['POSITION', 'NORMAL', 'COLOR_0', 'TEXCOORD_0', 'TANGENT'];
const VIEW = { w: 320, h: 480 };
const CHROMIUM = process.env.STDGEN_CHROMIUM || '/usr/bin/chromium';

const here = path.dirname(new URL(import.meta.url).pathname);
const args = process.argv.slice(2);
const selfTest = args.includes('--self-test');
const requireFace = args.includes('--require-face');
for (const a of args.filter((x) => x.startsWith('--') && x !== '--self-test' && x !== '--require-face')) {
  const m = /^--require-attribute=(.+)$/.exec(a);
  if (!m || !KNOWN_ATTRIBUTES.includes(m[1])) {
    console.error(`browser-check: unknown option '${a}' (--self-test, --require-face, --require-attribute=${KNOWN_ATTRIBUTES.join('|')})`);
    process.exit(2);
  }
  if (!REQUIRED_ATTRIBUTES.includes(m[1])) REQUIRED_ATTRIBUTES.push(m[1]);
}
const [glbPath, pngPath] = args.filter((a) => !a.startsWith('--'));
if (!glbPath || !pngPath) {
  console.error('usage: node check.mjs IN.glb OUT.png [--self-test]');
  process.exit(2);
}

// ---- the GLB container (glTF 2.0 binary: 12-byte header, JSON chunk, optional BIN chunk) ----
function readGlb(bytes, name) {
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  if (bytes.length < 20 || view.getUint32(0, true) !== 0x46546c67) throw new Error(`${name}: not a GLB file (bad magic)`);
  if (view.getUint32(4, true) !== 2) throw new Error(`${name}: GLB version ${view.getUint32(4, true)}, expected 2`);
  const jsonLength = view.getUint32(12, true);
  if (view.getUint32(16, true) !== 0x4e4f534a) throw new Error(`${name}: first chunk is not JSON`);
  const json = JSON.parse(new TextDecoder().decode(bytes.subarray(20, 20 + jsonLength)));
  let bin = new Uint8Array(0);
  const binStart = 20 + jsonLength;
  if (bytes.length >= binStart + 8) {
    const binLength = view.getUint32(binStart, true);
    bin = bytes.subarray(binStart + 8, binStart + 8 + binLength);
  }
  return { json, bin };
}

function writeGlb(json, bin) {
  const pad = (n) => (4 - (n % 4)) % 4;
  let text = Buffer.from(JSON.stringify(json));
  text = Buffer.concat([text, Buffer.alloc(pad(text.length), 0x20)]);
  const binPadded = Buffer.concat([Buffer.from(bin), Buffer.alloc(pad(bin.length), 0)]);
  const total = 12 + 8 + text.length + (bin.length ? 8 + binPadded.length : 0);
  const header = Buffer.alloc(20);
  header.writeUInt32LE(0x46546c67, 0);
  header.writeUInt32LE(2, 4);
  header.writeUInt32LE(total, 8);
  header.writeUInt32LE(text.length, 12);
  header.writeUInt32LE(0x4e4f534a, 16);
  const parts = [header, text];
  if (bin.length) {
    const binHeader = Buffer.alloc(8);
    binHeader.writeUInt32LE(binPadded.length, 0);
    binHeader.writeUInt32LE(0x004e4942, 4);
    parts.push(binHeader, binPadded);
  }
  return Buffer.concat(parts);
}

// What the file says each mesh node's primitives hold: layer name, primitive index, vertex count, triangle
// count, attribute names, material. A layer is one primitive, or (the body with the face layers) the layer
// followed by its overlays, each with its own textured material (iris: alpha mask, brow/lash: alpha blend).
function expectedMeshes(json, name) {
  const out = [];
  for (const node of json.nodes || []) {
    if (node.mesh === undefined) continue;
    const mesh = json.meshes[node.mesh];
    if (!mesh || mesh.primitives.length === 0) throw new Error(`${name}: node '${node.name}' has no primitives`);
    mesh.primitives.forEach((prim, i) => {
      if ((prim.mode ?? 4) !== 4) throw new Error(`${name}: mesh '${node.name}' primitive ${i} has mode ${prim.mode}, expected 4 (triangles)`);
      const vertices = json.accessors[prim.attributes.POSITION]?.count ?? 0;
      const indexCount = prim.indices !== undefined ? json.accessors[prim.indices].count : vertices;
      // A baked layer's material has a base colour texture and no COLOR_0 (glTF would multiply the two).
      const material = prim.material !== undefined ? json.materials?.[prim.material] : undefined;
      const textured = material?.pbrMetallicRoughness?.baseColorTexture !== undefined;
      out.push({
        name: node.name ?? mesh.name,
        mesh: node.mesh,
        primitive: i,
        vertices,
        triangles: indexCount / 3,
        attributes: Object.keys(prim.attributes).sort(),
        textured,
        material: material?.name ?? '',
        alphaMode: material?.alphaMode ?? 'OPAQUE',
      });
    });
  }
  return out;
}

// Every way three.js's view of the file can disagree with the file or with what stdgen promises.
function compare(expected, result) {
  const problems = [];
  if (!result.ok) return [`three.js could not load the file: ${result.error}`];
  if (!result.webgl) problems.push('no WebGL renderer string: the page did not get a WebGL context');
  const layers = expected.filter((m) => m.primitive === 0);
  const names = layers.map((m) => m.name);
  for (const want of REQUIRED_MESHES) {
    if (!names.includes(want)) problems.push(`missing mesh '${want}' (the file has: ${names.join(', ') || 'none'})`);
  }
  if (requireFace) {
    const body = expected.filter((m) => m.name === 'body').map((m) => m.material);
    for (const overlay of ['iris', 'brow_lash']) {
      if (!body.includes(overlay)) problems.push(`no ${overlay} overlay primitive on the body (its materials: ${body.join(', ')})`);
    }
  }
  const got = new Map(result.meshes.map((m) => [`${m.mesh}/${m.primitive}`, m]));
  if (result.meshes.length !== expected.length) {
    problems.push(`three.js made ${result.meshes.length} meshes (${result.meshes.map((m) => m.name).join(', ')}), the file has ${expected.length} primitives (${names.join(', ')})`);
  }
  for (const want of expected) {
    const label = want.primitive === 0 ? `mesh '${want.name}'` : `mesh '${want.name}' overlay ${want.primitive} ('${want.material}')`;
    const m = got.get(`${want.mesh}/${want.primitive}`);
    if (!m) {
      problems.push(`${label} is in the file but three.js made nothing of it`);
      continue;
    }
    if (m.vertices !== want.vertices) problems.push(`${label}: three.js has ${m.vertices} vertices, the file's POSITION accessor ${want.vertices}`);
    if (m.triangles !== want.triangles) problems.push(`${label}: three.js has ${m.triangles} triangles, the file's index accessor ${want.triangles}`);
    if (want.triangles === 0) problems.push(`${label} has no triangles`);
    if (m.attributes.join(',') !== want.attributes.join(',')) {
      problems.push(`${label}: three.js attributes [${m.attributes.join(', ')}], the file's [${want.attributes.join(', ')}]`);
    }
    let required;
    if (want.primitive > 0) {
      // An overlay is drawn from its own texture over the layer: UVs, a texture and a non-opaque material.
      required = ['POSITION', 'TEXCOORD_0'];
      if (!want.textured) problems.push(`${label}: the overlay's material has no base colour texture`);
      if (want.alphaMode === 'OPAQUE') problems.push(`${label}: the overlay's material is opaque`);
      if (want.alphaMode === 'MASK' && !(m.alphaTest > 0)) problems.push(`${label}: alpha mask in the file, three.js's material has no alphaTest`);
      if (want.alphaMode === 'BLEND' && !m.transparent) problems.push(`${label}: alpha blend in the file, three.js's material is not transparent`);
    } else {
      required = want.textured
        ? REQUIRED_ATTRIBUTES.filter((a) => a !== 'COLOR_0').concat(['TEXCOORD_0', 'TANGENT'])
        : REQUIRED_ATTRIBUTES;
    }
    if (want.textured && !m.textured) problems.push(`${label}: the file's material has a base colour texture, three.js's has none`);
    for (const a of required) {
      if (!want.attributes.includes(a)) problems.push(`${label} has no ${a} attribute (it has ${want.attributes.join(', ')})`);
    }
  }
  if (!(result.drawnTriangles > 0)) problems.push(`nothing was drawn (${result.drawnTriangles} triangles rendered)`);
  if (!(result.coverage > 0.03)) problems.push(`the character covers ${(100 * result.coverage).toFixed(2)} % of the front view, expected > 3 %`);
  if (!(result.meanBrightness > 40)) problems.push(`the character is dark: mean brightness ${result.meanBrightness.toFixed(1)} / 255 where drawn, expected > 40 (unlit?)`);
  return problems;
}

// ---- a tiny local server: the page, three from node_modules, and the models under /model/<key> ----
const models = new Map();
const types = { '.html': 'text/html', '.js': 'text/javascript', '.mjs': 'text/javascript' };
const threeRoot = path.join(here, 'node_modules', 'three');
if (!fs.existsSync(path.join(threeRoot, 'build', 'three.module.js'))) {
  console.error(`browser-check: ${threeRoot} is missing: run 'npm ci --prefix tools/browser-check' (scripts/setup does)`);
  process.exit(2);
}
const server = http.createServer((req, res) => {
  const url = decodeURIComponent(req.url.split('?')[0]);
  let body = null;
  let type = 'application/octet-stream';
  if (url === '/favicon.ico') {
    res.writeHead(204);
    res.end();
    return;
  }
  if (url === '/index.html') {
    body = fs.readFileSync(path.join(here, 'index.html'));
    type = types['.html'];
  } else if (url.startsWith('/model/')) {
    body = models.get(url.slice('/model/'.length)) ?? null;
    type = 'model/gltf-binary';
  } else if (url.startsWith('/three/')) {
    const file = path.resolve(threeRoot, url.slice('/three/'.length));
    if (file.startsWith(threeRoot + path.sep) && fs.existsSync(file) && fs.statSync(file).isFile()) {
      body = fs.readFileSync(file);
      type = types[path.extname(file)] || type;
    }
  }
  if (body === null) {
    res.writeHead(404);
    res.end();
    return;
  }
  res.writeHead(200, { 'content-type': type });
  res.end(body);
});
server.listen(0, '127.0.0.1');
await new Promise((resolve) => server.on('listening', resolve));
const port = server.address().port;

const browser = await chromium.launch({
  executablePath: CHROMIUM,
  args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--ignore-gpu-blocklist',
    '--disable-background-networking', '--disable-component-update', '--disable-sync', '--no-first-run'],
});

// Loads one model in a fresh page; returns [problems, result].
async function checkModel(key, bytes, screenshot) {
  models.set(key, bytes);
  const page = await browser.newPage({ viewport: { width: VIEW.w * 2, height: VIEW.h } });
  const pageErrors = [];
  page.on('pageerror', (e) => pageErrors.push(String(e)));
  page.on('console', (m) => { if (m.type() === 'error') pageErrors.push(m.text().slice(0, 300)); });
  let expected;
  let problems;
  let result = null;
  try {
    expected = expectedMeshes(readGlb(new Uint8Array(bytes), key).json, key);
  } catch (e) {
    expected = null;
    problems = [String(e.message || e)];
  }
  await page.goto(`http://127.0.0.1:${port}/index.html?model=/model/${key}&w=${VIEW.w}&h=${VIEW.h}`);
  await page.waitForFunction(() => window.STDGEN_RESULT, null, { timeout: 120000 });
  result = await page.evaluate(() => window.STDGEN_RESULT);
  if (expected) problems = compare(expected, result);
  if (!result.ok && expected === null) problems.push(`three.js could not load the file: ${result.error}`);
  for (const e of pageErrors) problems.push(`page error: ${e}`);
  if (screenshot) await page.screenshot({ path: screenshot });
  await page.close();
  return [problems, result];
}

let failed = false;
const started = Date.now();
try {
  const bytes = fs.readFileSync(glbPath);
  fs.mkdirSync(path.dirname(path.resolve(pngPath)), { recursive: true });
  const [problems, result] = await checkModel('character.glb', bytes, pngPath);
  for (const m of result.meshes || []) console.log(`browser-check: mesh ${m.name}: ${m.vertices} vertices, ${m.triangles} triangles, [${m.attributes.join(', ')}]`);
  if (result.ok) {
    console.log(`browser-check: WebGL '${result.webgl}', ${result.drawnTriangles} triangles drawn, front view ${(100 * result.coverage).toFixed(1)} % covered, mean brightness ${result.meanBrightness.toFixed(0)}`);
  }
  for (const p of problems) console.error(`browser-check: FAIL ${glbPath}: ${p}`);
  failed = problems.length > 0;
  if (!failed) console.log(`browser-check: PASS ${glbPath}: ${result.meshes.length} meshes (primitives) match the file; screenshot ${pngPath}`);

  if (selfTest) {
    const { json, bin } = readGlb(new Uint8Array(bytes), glbPath);
    const renamed = structuredClone(json);
    renamed.nodes.forEach((n) => { if (n.name === 'hair') n.name = 'hxir'; });
    if (renamed.meshes) renamed.meshes.forEach((m) => { if (m.name === 'hair') m.name = 'hxir'; });
    // The attribute that colours a layer: TEXCOORD_0 when it is baked, COLOR_0 otherwise.
    const baked = expectedMeshes(json, glbPath).some((m) => m.primitive === 0 && m.textured);
    const colourAttribute = baked ? 'TEXCOORD_0' : 'COLOR_0';
    const noColour = structuredClone(json);
    noColour.meshes.forEach((m) => { delete m.primitives[0].attributes[colourAttribute]; });
    const cases = [
      ['renamed-hair.glb', writeGlb(renamed, bin), "missing mesh 'hair'"],
      ['no-colour.glb', writeGlb(noColour, bin), `has no ${colourAttribute} attribute`],
      ['truncated.glb', bytes.subarray(0, Math.floor(bytes.length / 2)), 'could not load'],
    ];
    if (requireFace) {
      const noLash = structuredClone(json);
      noLash.meshes.forEach((m) => { m.primitives = m.primitives.filter((p) => json.materials?.[p.material]?.name !== 'brow_lash'); });
      cases.push(['no-brow-lash.glb', writeGlb(noLash, bin), 'no brow_lash overlay']);
    }
    for (const [key, broken, message] of cases) {
      const [brokenProblems] = await checkModel(key, broken, null);
      if (brokenProblems.some((p) => p.includes(message))) {
        console.log(`browser-check: self-test ${key}: refused as expected (${brokenProblems.find((p) => p.includes(message))})`);
      } else {
        failed = true;
        console.error(`browser-check: FAIL self-test ${key}: expected a problem containing "${message}", got: ${JSON.stringify(brokenProblems)}`);
      }
    }
  }
} catch (e) {
  failed = true;
  console.error(`browser-check: FAIL ${glbPath}: ${e.stack || e}`);
} finally {
  await browser.close();
  server.close();
}
console.log(`browser-check: ${((Date.now() - started) / 1000).toFixed(1)} s`);
process.exit(failed ? 1 : 0);
