"""The cell's own checks and margins around the policy's choice: does the box stand
(`support`), how much room each side needs (`clearance`)."""
