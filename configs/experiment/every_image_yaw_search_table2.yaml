# @package _global_
# The named mode every_image_yaw_search (issue 17; configs/bish/every_image_yaw_search.yaml, chosen on fold seed
# 100: experiments/selection/) in Table II's protocol: PSB 15 categories, Pi1, 4-fold CV, fold seed 0, with the
# labels of every test cloud saved (examples/, for the report's worst and best clouds; research-only data, not
# committed). Its 10 x 4 run for Table III: experiment=every_image_yaw_search.
#   bishtorch evaluate experiment=every_image_yaw_search_table2
defaults:
  - override /data: psb15
  - override /params: pi1
  - override /bish: every_image_yaw_search
  - override /mode: clean
  - override /protocol: cv4
experiment_name: every_image_yaw_search_table2
table: II
threads: 1
name: ${data.name}-${params.id}-${bish.mode}-every_image_yaw_search
protocol:
  examples_per_category: 20
