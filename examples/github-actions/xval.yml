# xval in GitHub Actions: compare the simulators against the committed baseline
# on every push and pull request, and show the verdict where CI shows tests.
#
# Copy this file to .github/workflows/xval.yml in the repository that holds the
# xval project (your fork, or your robot's copy of it) and commit
# reports/baseline.json first (see "Use in CI" in the README):
#
#   xval compare --update-baseline        # writes reports/baseline.json from an agreeing run
#
# What the job does:
#   1. installs xval and its engines (MuJoCo, DART, Bullet) from the project;
#   2. runs `xval compare --baseline reports/baseline.json --junit reports/junit.xml`:
#      exit 1 on a discrepancy or a regression against the baseline fails the job;
#      the JUnit file has one test case per simulator x scenario x check, and the
#      job summary page shows the verdict (xval appends it to $GITHUB_STEP_SUMMARY);
#   3. uploads the run folder reports/latest (report.html, plots, MCAP logs) and the
#      JUnit file as the artifact "xval-report", also when the comparison failed;
#   4. publishes the JUnit file as a check with one annotation per failing check
#      (mikepenz/action-junit-report; it needs the "checks: write" permission).
name: xval

on:
  push:
  pull_request:

permissions:
  contents: read
  checks: write

jobs:
  compare:
    runs-on: ubuntu-latest
    timeout-minutes: 30
    steps:
      - uses: actions/checkout@v4

      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
          cache: pip

      - name: Install xval
        run: python -m pip install -e .

      - name: Compare against the baseline
        run: xval compare --baseline reports/baseline.json --junit reports/junit.xml

      - name: Upload the run folder
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: xval-report
          path: |
            reports/latest
            reports/junit.xml
          if-no-files-found: warn

      - name: Publish the JUnit results
        if: always()
        uses: mikepenz/action-junit-report@v5
        with:
          report_paths: reports/junit.xml
          check_name: xval
          include_passed: true
