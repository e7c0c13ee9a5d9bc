#!/bin/sh
# Run every examples/*.py headless with a timeout; fail if any fails (CI runs this).
# Usage: sh examples/run_all.sh [PYTHON]   (default: python3, or $PYTHON)
set -u
here=$(cd "$(dirname "$0")" && pwd)
py=${1:-${PYTHON:-python3}}
limit=${EXAMPLE_TIMEOUT:-120}
export MPLBACKEND=Agg
failed=0
for script in "$here"/*.py; do
    name=$(basename "$script")
    start=$(date +%s)
    if timeout "$limit" "$py" "$script" > /dev/null 2> "/tmp/dentnav-example-$$.err"; then
        echo "ok    $name ($(( $(date +%s) - start )) s)"
    else
        code=$?
        echo "FAIL  $name (exit $code after $(( $(date +%s) - start )) s)"
        tail -n 20 "/tmp/dentnav-example-$$.err" | sed 's/^/      /'
        failed=$((failed + 1))
    fi
done
rm -f "/tmp/dentnav-example-$$.err"
if [ "$failed" -ne 0 ]; then
    echo "$failed example(s) failed"
    exit 1
fi
echo "all examples passed"
