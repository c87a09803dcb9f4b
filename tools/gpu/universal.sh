# One leg of the universal teacher (stage 1 on the corpus and the real clips). The first leg on a machine rebuilds
# the corpus in the user cache with 16 processes (timed, into corpus.txt). Every leg continues runs/universal when
# the machine has it, else a carried portable checkpoint of an earlier lease's leg on the same corpus
# (.gpu/universal_portable.pt.0*: its optimiser, learning rate, sampler and penalty scale go on), else starts from
# INIT at full penalties (default: the shipped teacher; SCORE_INIT=1 scores it first); it trains for BUDGET seconds
# with real clips weighing REAL_WEIGHT in the start draws, and scores the checkpoint per evaluation group on SPLITS
# (default: test; none with SPLITS=" "). Back: the shipped policy, the portable checkpoint in 15-MB parts
# (universal_portable.pt.NN, for the next lease's .gpu/), the leg's log, the scores (summary JSON and per-clip CSV),
# the run's TensorBoard events. LEG: the leg's number (names the files).
#
# DETACH=1 runs the training in a session of its own that outlives the call, so that one leg can train longer than
# a call may last and pays the dataset read, kernel builds and graph capture (about 140 s) once: the call that starts
# it, and every later call with the same LEG, waits up to WAIT seconds (default 560) for it, returns its log so far,
# and once it has ended ships and scores as above; a call that leaves it training returns its latest checkpoint,
# shipped, as teacher_universal_partial.pt. Keep the calls within 30 s of each other, or the machine is lost.
source tools/gpu/common.sh
call_start=$(date +%s)
BUDGET=${BUDGET:-420}
LEG=${LEG:-1}
INIT=${INIT:-checkpoints/teacher.pt}
REAL_WEIGHT=${REAL_WEIGHT:-1}
WAIT=${WAIT:-560}
RUN=runs/universal  # the detached training reaches the same folder through a link (below)
DATA="--corpus --workers 16 --real"
score() {  # score CHECKPOINT SPLIT TAG
  python train/evaluate.py --checkpoint "$1" $DATA --split "$2" --device cuda --env-count 4096 \
    --out-dir /tmp/eval_$3 > /tmp/eval_$3.log 2>&1
  tail -8 /tmp/eval_$3.log
  cp /tmp/eval_$3/summary.json $OUT/summary_$3.json; cp /tmp/eval_$3/clips.csv $OUT/clips_$3.csv
}
send_back() {  # send_back CHECKPOINT PORTABLE NAME: CHECKPOINT shipped as NAME, the events, PORTABLE in parts
  python train/ship.py $1 $OUT/$3 >> $OUT/leg$LEG.log 2>&1
  tar -czf $OUT/tensorboard_leg$LEG.tgz -C $RUN tensorboard  # the periodic evaluations, for the curve
  in_parts $2 universal_portable.pt
}
finish() {  # send back, score
  send_back $RUN/checkpoint.pt $RUN/portable.pt teacher_universal.pt
  for split in ${SPLITS-test}; do score $RUN/checkpoint.pt $split leg${LEG}_$split; done
}
if [ ! -f /tmp/ucache/.corpus ]; then
  start=$(date +%s)
  python train/dataset.py list $DATA > $OUT/corpus.txt 2>&1 && touch /tmp/ucache/.corpus
  echo "corpus built in $(( $(date +%s) - start )) s on $(nproc) cores" | tee -a $OUT/corpus.txt
  tail -3 $OUT/corpus.txt
fi
if [ -f $RUN/checkpoint.pt ]; then FROM="--resume $RUN/checkpoint.pt"
elif [ -f .gpu/universal_portable.pt.00 ]; then
  cat .gpu/universal_portable.pt.0* > /tmp/universal_portable.pt; FROM="--resume /tmp/universal_portable.pt"
else
  FROM="--init $INIT --curriculum.start 1.0"
  if [ -n "$SCORE_INIT" ]; then score $INIT test leg0_test; fi
fi
TRAIN="python train/teacher.py --device cuda --env-count 4096 $DATA --run-dir $RUN --time-budget-s $BUDGET"
TRAIN="$TRAIN --eval-every 100 --iterations 100000 --reward.keypoint-sigma 0.15 --real-clip-weight $REAL_WEIGHT"
if [ -z "$DETACH" ]; then
  echo "universal leg $LEG: $FROM, budget $BUDGET s"
  $TRAIN $FROM 2>&1 | quiet > $OUT/leg$LEG.log
  tail -3 $OUT/leg$LEG.log
  finish
  exit
fi
leg=/tmp/universal_leg$LEG  # .log, .rc (once ended), src/ (the code it runs)
if [ ! -d $leg.src ]; then
  echo "universal leg $LEG (detached): $FROM, budget $BUDGET s"
  mkdir -p $leg.src runs && cp -a train unitracker checkpoints assets pyproject.toml $leg.src/
  ln -s $PWD/runs $leg.src/runs
  (cd $leg.src && PYTHONPATH=/tmp/site:$leg.src setsid nohup bash -c "$TRAIN $FROM > $leg.log 2>&1; echo \$? > $leg.rc" \
    < /dev/null > /dev/null 2>&1 &)
fi
while [ ! -f $leg.rc ] && [ $(( $(date +%s) - call_start )) -lt $WAIT ]; do sleep 5; done
quiet < $leg.log > $OUT/leg$LEG.log
tail -3 $OUT/leg$LEG.log
if [ -f $leg.rc ]; then echo "leg $LEG ended with exit code $(cat $leg.rc)"; finish
else  # what it has so far, in case the machine is lost before the end
  echo "leg $LEG still training after $(( $(date +%s) - call_start )) s of this call"
  if [ -f $RUN/checkpoint.pt ]; then  # copies: the training may write the next ones meanwhile
    cp $RUN/checkpoint.pt /tmp/partial.pt && cp $RUN/portable.pt /tmp/partial_portable.pt &&
      send_back /tmp/partial.pt /tmp/partial_portable.pt teacher_universal_partial.pt
  fi
fi
