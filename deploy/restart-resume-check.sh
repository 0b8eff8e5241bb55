#!/bin/bash
# Manual run of the e2e scenario: SIGKILL the master at FRACTION of spheres_big, restart it on the same port.
# Usage: deploy/restart-resume-check.sh PERCENT (expects /tmp/dur-rss/reyes and ./scn with tests/scenes/farm, ./ref.tif from reyes render).
set -u
B=/tmp/dur-rss/reyes; F=$1; D=/tmp/dur-e2e/d$F; rm -rf $D; mkdir -p $D
$B master --listen 127.0.0.1:0 --lease-timeout 2 --addr-file $D/addr --data-dir $D/m 2>$D/m1.log & MP=$!
while [ ! -f $D/addr ]; do sleep 0.05; done; A=$(cat $D/addr); export REYES_MASTER=http://$A
$B worker --threads 1 --name a 2>/dev/null & W1=$!
$B worker --threads 1 --name b 2>/dev/null & W2=$!
ID=$(cd scn && $B submit spheres_big.rib)
while :; do L=$($B job $ID | sed -n 2p); B2=$(echo "$L" | grep -o 'buckets [0-9]*/[0-9]*'); d=${B2#buckets }; d=${d%/*}; t=${B2#*/}; if [ -n "$d" ] && [ "$t" -gt 0 ] && [ $((d*100)) -ge $((F*t)) ]; then break; fi; sleep 0.005; done
sleep 0.3; kill -9 $MP; wait $MP 2>/dev/null; echo "killed at $d/$t"
rm -f $D/addr; $B master --listen $A --lease-timeout 2 --addr-file $D/addr --data-dir $D/m 2>$D/m2.log & MP=$!
while ! $B job $ID 2>/dev/null | head -1 | grep -q "  done  "; do sleep 0.2; done
$B job $ID > $D/job.txt; R=$(grep -o 'buckets restored [0-9]*' $D/job.txt | grep -o '[0-9]*$'); RR=$(grep -o ': [0-9]* buckets' $D/job.txt | grep -o '[0-9]*' | paste -sd+ | bc)
echo "fraction $F%: seen done $d/$t, restored $R, rendered again $RR (sum $((R+RR)))"
grep "frame resumed" $D/m2.log | sed 's/.*frame resumed/frame resumed/'
(cd $D && $B fetch $ID -o out.tif >/dev/null) && cmp $D/out.tif /tmp/dur-e2e/ref.tif && echo "byte-identical"
kill $MP $W1 $W2
