# Stage 3, batch: a residual on the shipped student over the 10 real test clips it fails (docs/results/real/).
# Continues runs/adapt/real_test10 when this machine has it. ADAPT_BUDGET: seconds of training. Back: the shipped
# adapted policy in 15 MB parts, the log and the tensorboard logs (with the decoder's moving average as eval_ema/*).
source tools/gpu/common.sh
ADAPT_BUDGET=${ADAPT_BUDGET:-480}
RUN=runs/adapt/real_test10
FROM=$(resume_from $RUN)
python train/adapt.py --device cuda --env-count 4096 --student checkpoints/student.pt --real --families \
  --from-csv docs/results/real/student_test_clips.csv --worst 10 --run-dir $RUN --eval-every 25 --save-every 50 \
  --ema-decay 0.9 --iterations 5000 --time-budget-s $ADAPT_BUDGET $FROM 2>&1 | quiet | tail -60 > $OUT/batch_real.log
python train/ship.py $RUN/checkpoint.pt /tmp/real_residual.pt >> $OUT/batch_real.log 2>&1
in_parts /tmp/real_residual.pt real_residual.pt
tar -czf $OUT/batch_real_tb.tgz $RUN/tensorboard $RUN/config.json
