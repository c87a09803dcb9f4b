# Stage 2 from the shipped teacher: the CVAE and the MLP-DAgger baseline side by side on one GPU, with equal budgets
# (ITERATIONS each, the shipped student's 200 by default; BUDGET: seconds of training each, a safety stop; NOISE: the
# observation noise level trained with, 0 by default; CVAE_FLAGS: more train/student.py flags for the CVAE alone, e.g.
# "--kl-weight 0.01 --prior-action-weight 1", the deployed-path loss of docs/results, Stage 2, in runs/students/cvae+;
# SEED: the run seed of both, also the learner's, 0 by default; another goes to runs/students/<arch>_seed<SEED> and
# returns as student_<arch>_seed<SEED>[_ema|_avg].pt). Continues runs/students/<arch> when this machine has it.
# Back: both shipped students, each also as the weight average of its last three kept checkpoints (25 iterations
# apart; `_avg`) and as the moving average of its weights kept in training (decay EMA, 0.95 by default; `_ema`), and
# one archive of their logs, configs and tensorboard logs (the last lines of the logs are printed).
source tools/gpu/common.sh
BUDGET=${BUDGET:-500}
mkdir -p runs/students
for ARCH in cvae mlp; do
  RUN=runs/students/$ARCH; EXTRA=""; TAG=""
  if [ $ARCH = cvae ] && [ -n "${CVAE_FLAGS:-}" ]; then RUN=runs/students/cvae+; EXTRA=$CVAE_FLAGS; fi
  if [ "${SEED:-0}" != 0 ]; then TAG=_seed$SEED; RUN=$RUN$TAG; fi
  BACK=$OUT/student_$ARCH$TAG
  FROM=$(resume_from $RUN)
  ( python train/student.py --device cuda --env-count 2048 --iterations ${ITERATIONS:-200} --arch $ARCH \
      --noise-level ${NOISE:-0} --teacher checkpoints/teacher.pt --eval-every 0 --save-every 25 --keep-every 25 \
      --dagger.ema-decay ${EMA:-0.95} --seed ${SEED:-0} --dagger.seed ${SEED:-0} --time-budget-s $BUDGET \
      --run-dir $RUN $FROM $EXTRA \
      2>&1 | quiet | tail -30 > $RUN.log
    python train/ship.py $RUN/checkpoint.pt $BACK.pt --deployable --half >> $RUN.log 2>&1
    python train/ship.py $RUN/checkpoint.pt ${BACK}_ema.pt --deployable --half --ema >> $RUN.log 2>&1
    KEPT=($(ls $RUN/kept | sort -n | tail -3))
    if [ ${#KEPT[@]} = 3 ]; then
      python train/ship.py $RUN/kept/${KEPT[2]} ${BACK}_avg.pt --deployable --half \
        --average $RUN/kept/${KEPT[0]} $RUN/kept/${KEPT[1]} >> $RUN.log 2>&1
    fi ) &
done
wait
tar -czf $OUT/students_logs.tgz runs/students/*.log runs/students/*/tensorboard runs/students/*/config.json
tail -n 4 runs/students/*.log
ls -la $OUT
