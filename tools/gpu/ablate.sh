# One stage-2 sweep of train/ablate.py from the shipped teacher, every value trained at once on the leased GPU (2048
# envs each; ITERATIONS, 200 by default; BUDGET: seconds of training per value in this call, 420 by default; the moving
# average of the weights kept at decay EMA, 0.95 by default), then, with STAGE=eval or both, each value's moving
# average scored on this GPU on both splits at NOISE_LEVELS ("0" by default).
# SWEEP: latent|future|kl|arch|free|prior (arch by default); VALUES: its values (the paper's by default); SEED: the run
# seed of every value, also the learner's (0 by default); FLAGS: more train/student.py flags for every value; TAG:
# a name that tells two runs of one sweep and seed apart (e.g. TAG=noise1 FLAGS="--noise-level 1"; without it they
# share their run directories, and the second continues the first).
# STAGE: train (continue the runs, score nothing), eval (score them as they stand) or both (the default). A cut run
# continues in the next call with the same variables while this machine keeps it.
# DEVICE: the device (cuda by default).
# DATA: the dataset of training and evaluation (e.g. DATA="--corpus --workers 16 --real"; the embedded default set
# by default); the tables then also come per evaluation group (groups.md).
# Back: ablate_<SWEEP>_seed<SEED>[_<TAG>].tgz (tables, evaluation summaries and clip CSVs; each run's config, log and
# tensorboard log) and, after an evaluation, the moving averages as deployable float16 checkpoints in
# ablate_<SWEEP>_seed<SEED>[_<TAG>]_ema.tar.NN parts (`cat` them).
source tools/gpu/common.sh >/dev/null
SWEEP=${SWEEP:-arch}; SEED=${SEED:-0}; STAGE=${STAGE:-both}
NAME=ablate_${SWEEP}_seed$SEED${TAG:+_$TAG}; RUNS=runs/$NAME
case $STAGE in train) MODE=--train-only ;; eval) MODE=--eval-only ;; both) MODE= ;;
  *) echo "STAGE must be train, eval or both, not $STAGE"; exit 2 ;; esac
python train/ablate.py $SWEEP ${VALUES:+--values $VALUES} --device ${DEVICE:-cuda} --parallel --ema $MODE \
  --splits train test --noise-levels ${NOISE_LEVELS:-0} --runs-dir $RUNS --out-dir out/$NAME ${DATA:-} -- \
  --env-count 2048 --iterations ${ITERATIONS:-200} --teacher checkpoints/teacher.pt --eval-every 0 --save-every 25 \
  --dagger.ema-decay ${EMA:-0.95} --seed $SEED --dagger.seed $SEED --time-budget-s ${BUDGET:-420} ${FLAGS:-} \
  2>&1 | quiet | tail -n 3
for RUN in $RUNS/$SWEEP/*/; do tail -n 2 $RUN/train.log | cut -c1-300; done
tar -czf $OUT/$NAME.tgz $(ls -d out/$NAME 2>/dev/null) $RUNS/$SWEEP/*/{config.json,train.log,tensorboard}
if [ $STAGE != train ]; then
  mkdir -p /tmp/$NAME
  for RUN in $RUNS/$SWEEP/*/; do
    python train/ship.py $RUN/checkpoint.pt /tmp/$NAME/$(basename $RUN)_ema.pt --deployable --half --ema >/dev/null
  done
  tar -cf /tmp/$NAME.tar -C /tmp $NAME && in_parts /tmp/$NAME.tar ${NAME}_ema.tar
  cat out/$NAME/$SWEEP/table.md
fi
