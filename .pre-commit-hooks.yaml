# pre-commit hook manifest (https://pre-commit.com): `dqtool validate` on the skinned assets a commit touches.
# Settings come from [tool.dqtool.validate] in pyproject.toml (or dqtool.toml), as on the command line.
- id: dqtool-validate
  name: dqtool validate
  description: Check skinned glTF/GLB/USD assets against what dual quaternion skinning with bulge compensation needs.
  entry: dqtool validate
  language: python
  files: (?i)\.(gltf|glb|usd|usda|usdc|usdz)$
  types: [file]
