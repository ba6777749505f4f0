// Runs the Khronos glTF-Validator on one or more files and prints a JSON array of reports on stdout.
//
// Usage: node tests/validate_gltf.mjs FILE [FILE ...]
// External resources (.bin, images) are loaded relative to each file; a missing one is reported by the
// validator as an IO_ERROR issue.  A rejected promise (unreadable input, unknown format) exits 1.
import { readFile } from "node:fs/promises";
import { createRequire } from "node:module";
import path from "node:path";
import { fileURLToPath } from "node:url";

const repoRoot = path.resolve(path.dirname(fileURLToPath(import.meta.url)), "..");
const validator = createRequire(path.join(repoRoot, "package.json"))("gltf-validator");

async function validateFile(file) {
  const bytes = new Uint8Array(await readFile(file));
  const directory = path.dirname(path.resolve(file));
  return validator.validateBytes(bytes, {
    uri: path.basename(file),
    maxIssues: 0,
    writeTimestamp: false,
    externalResourceFunction: async (uri) =>
      new Uint8Array(await readFile(path.resolve(directory, decodeURIComponent(uri)))),
  });
}

async function main(files) {
  if (files.length === 0) {
    throw new Error("usage: node validate_gltf.mjs FILE [FILE ...]");
  }
  const reports = [];
  for (const file of files) {
    reports.push(await validateFile(file));
  }
  process.stdout.write(JSON.stringify(reports));
}

main(process.argv.slice(2)).catch((error) => {
  process.stderr.write(`glTF validation failed: ${error}\n`);
  process.exit(1);
});
