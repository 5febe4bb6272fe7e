// Validates glTF/GLB files with the Khronos glTF validator.
// Usage: node validate.mjs FILE...
// Prints one JSON line per file: {"file", "numErrors", "numWarnings", "numInfos", "numHints", "messages"}
// and exits 1 when any file has an error (2 on a usage or read failure).
import { readFile } from "node:fs/promises";
import path from "node:path";
import validator from "gltf-validator";

const files = process.argv.slice(2);
if (files.length === 0) {
  console.error("usage: node validate.mjs FILE...");
  process.exit(2);
}

let failed = false;
for (const file of files) {
  let bytes;
  try {
    bytes = new Uint8Array(await readFile(file));
  } catch (e) {
    console.error(`${file}: ${e.message}`);
    process.exit(2);
  }
  const report = await validator.validateBytes(bytes, {
    uri: path.basename(file),
    maxIssues: 100,
    writeTimestamp: false,
    // Side files (.bin) resolve next to the validated file.
    externalResourceFunction: (uri) =>
      readFile(path.join(path.dirname(file), decodeURIComponent(uri))).then(
        (b) => new Uint8Array(b),
      ),
  });
  const i = report.issues;
  console.log(
    JSON.stringify({
      file,
      numErrors: i.numErrors,
      numWarnings: i.numWarnings,
      numInfos: i.numInfos,
      numHints: i.numHints,
      messages: i.messages.map((m) => ({
        code: m.code,
        severity: m.severity,
        pointer: m.pointer,
        message: m.message,
      })),
    }),
  );
  if (i.numErrors > 0) failed = true;
}
process.exit(failed ? 1 : 0);
