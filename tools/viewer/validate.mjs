// Validate glTF files with the Khronos glTF-Validator and print one JSON line per file:
//   node validate.mjs a.glb b.gltf ...
// {"file", "errors", "warnings", "infos", "hints", "messages": [{"code", "severity", "pointer", "message"}]}
// External resources (buffers, images beside a .gltf) are read from the file's folder.
import { readFile } from "node:fs/promises";
import path from "node:path";
import validator from "gltf-validator";

const SEVERITY = ["error", "warning", "info", "hint"];

for (const file of process.argv.slice(2)) {
  const bytes = new Uint8Array(await readFile(file));
  const report = await validator.validateBytes(bytes, {
    uri: path.basename(file),
    maxIssues: 0, // every issue
    externalResourceFunction: async (uri) =>
      new Uint8Array(await readFile(path.resolve(path.dirname(file), decodeURIComponent(uri)))),
  });
  const issues = report.issues;
  console.log(JSON.stringify({
    file,
    errors: issues.numErrors,
    warnings: issues.numWarnings,
    infos: issues.numInfos,
    hints: issues.numHints,
    messages: issues.messages.map((m) => ({
      code: m.code, severity: SEVERITY[m.severity], pointer: m.pointer, message: m.message,
    })),
  }));
}
