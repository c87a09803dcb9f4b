# One leg of stage 1 with the real clips (--real). Continues runs/teacher_real when this machine has it, else a
# carried portable checkpoint (.gpu/teacher_real_portable.pt.0*, from a leg of an earlier lease), else starts from
# the shipped teacher at full penalties, with its keypoint kernel width (SIGMA, default 0.15, that of its last leg).
# BUDGET: seconds of training. Back: the shipped policy, the portable checkpoint in 15 MB parts (files come back at
# 16 MiB at most), the log and the tensorboard logs.
source tools/gpu/common.sh
BUDGET=${BUDGET:-480}
RUN=runs/teacher_real
if [ -f $RUN/checkpoint.pt ]; then FROM="--resume $RUN/checkpoint.pt"
elif [ -f .gpu/teacher_real_portable.pt.00 ]; then
  cat .gpu/teacher_real_portable.pt.0* > /tmp/trp.pt; FROM="--resume /tmp/trp.pt"
else FROM="--init checkpoints/teacher.pt --curriculum.start 1.0"; fi
echo "teacher leg: $FROM, budget $BUDGET s"
python train/teacher.py --device cuda --env-count 4096 --real --run-dir $RUN --time-budget-s $BUDGET \
  --eval-every 100 --iterations 5000 --reward.keypoint-sigma ${SIGMA:-0.15} $FROM 2>&1 | quiet | tail -40 > $OUT/teacher_real.log
python train/ship.py $RUN/checkpoint.pt $OUT/teacher_real.pt >> $OUT/teacher_real.log 2>&1
in_parts $RUN/portable.pt teacher_real_portable.pt
tar -czf $OUT/teacher_real_tb.tgz $RUN/tensorboard $RUN/config.json
