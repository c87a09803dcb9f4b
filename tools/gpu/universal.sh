# One leg of the universal teacher (stage 1 on the corpus and the real clips). The first leg on a machine rebuilds
# the corpus in the user cache with 16 processes (timed, into corpus.txt). Every leg continues runs/universal, or
# starts from INIT at full penalties (default: the shipped teacher; SCORE_INIT=1 scores it first), trains for BUDGET
# seconds with real clips weighing REAL_WEIGHT in the start draws, and scores the checkpoint per evaluation group on
# SPLITS (default: test; none with SPLITS=" "). Back: the shipped policy, the leg's log, the scores (summary JSON and
# per-clip CSV), the run's TensorBoard events. LEG: the leg's number (names the files).
source tools/gpu/common.sh
BUDGET=${BUDGET:-420}
LEG=${LEG:-1}
INIT=${INIT:-checkpoints/teacher.pt}
REAL_WEIGHT=${REAL_WEIGHT:-1}
RUN=runs/universal
DATA="--corpus --workers 16 --real"
score() {  # score CHECKPOINT SPLIT TAG
  python train/evaluate.py --checkpoint "$1" $DATA --split "$2" --device cuda --env-count 4096 \
    --out-dir /tmp/eval_$3 > /tmp/eval_$3.log 2>&1
  tail -8 /tmp/eval_$3.log
  cp /tmp/eval_$3/summary.json $OUT/summary_$3.json; cp /tmp/eval_$3/clips.csv $OUT/clips_$3.csv
}
if [ ! -f /tmp/ucache/.corpus ]; then
  start=$(date +%s)
  python train/dataset.py list $DATA > $OUT/corpus.txt 2>&1 && touch /tmp/ucache/.corpus
  echo "corpus built in $(( $(date +%s) - start )) s on $(nproc) cores" | tee -a $OUT/corpus.txt
  tail -3 $OUT/corpus.txt
fi
if [ -f $RUN/checkpoint.pt ]; then FROM="--resume $RUN/checkpoint.pt"
else
  FROM="--init $INIT --curriculum.start 1.0"
  if [ -n "$SCORE_INIT" ]; then score $INIT test leg0_test; fi
fi
echo "universal leg $LEG: $FROM, budget $BUDGET s"
python train/teacher.py --device cuda --env-count 4096 $DATA --run-dir $RUN --time-budget-s $BUDGET \
  --eval-every 100 --iterations 100000 --reward.keypoint-sigma 0.15 --real-clip-weight $REAL_WEIGHT $FROM 2>&1 | quiet > $OUT/leg$LEG.log
tail -3 $OUT/leg$LEG.log
python train/ship.py $RUN/checkpoint.pt $OUT/teacher_universal.pt >> $OUT/leg$LEG.log 2>&1
tar -czf $OUT/tensorboard_leg$LEG.tgz -C $RUN tensorboard  # the periodic evaluations, for the curve
for split in ${SPLITS-test}; do score $RUN/checkpoint.pt $split leg${LEG}_$split; done
