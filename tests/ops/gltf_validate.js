// Validate a glTF/GLB file with the Khronos glTF validator (npm gltf-validator).
// usage: NODE_PATH=<dir>/node_modules node gltf_validate.js file.glb
// Prints the validator's report as JSON; exit code 0 when it has no errors, 1 otherwise, 2 on failure.
const fs = require('fs');
const validator = require('gltf-validator');

const path = process.argv[2];
const data = new Uint8Array(fs.readFileSync(path));
validator.validateBytes(data, {uri: path, maxIssues: 100})
  .then((report) => {
    console.log(JSON.stringify(report));
    process.exit(report.issues.numErrors === 0 ? 0 : 1);
  })
  .catch((err) => {
    console.error('validation failed: ' + err);
    process.exit(2);
  });
