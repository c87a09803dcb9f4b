# teacher_real and batch_real side by side on one GPU (8 files back, the most a call returns).
source tools/gpu/common.sh > /dev/null
BUDGET=${BUDGET:-440} bash tools/gpu/teacher_real.sh &
ADAPT_BUDGET=${ADAPT_BUDGET:-440} bash tools/gpu/batch_real.sh &
wait
tar -cf $OUT/tb.tar -C $OUT teacher_real_tb.tgz batch_real_tb.tgz && rm $OUT/teacher_real_tb.tgz $OUT/batch_real_tb.tgz
ls -la $OUT
