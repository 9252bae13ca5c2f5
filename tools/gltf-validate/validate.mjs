// Validates GLB files with the Khronos glTF-Validator; exits non-zero on any error or warning.
import validator from 'gltf-validator';
import fs from 'fs';

let bad = 0;
for (const path of process.argv.slice(2)) {
    const data = new Uint8Array(fs.readFileSync(path));
    const report = await validator.validateBytes(data, { maxIssues: 100 });
    const i = report.issues;
    console.log(`${path}: ${i.numErrors} errors, ${i.numWarnings} warnings, ${i.numInfos} infos, ${i.numHints} hints`);
    for (const m of i.messages) console.log(`  [${m.severity}] ${m.code}: ${m.message} ${m.pointer ?? ''}`);
    bad += i.numErrors + i.numWarnings;
}
process.exit(bad > 0 ? 1 : 0);
