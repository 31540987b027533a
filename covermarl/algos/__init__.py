"""covermarl.algos: discrete MADDPG (`maddpg`) and the masked Gumbel-softmax helpers (`gumbel`).

`covermarl.algos.maddpg` imports torch; import it explicitly (this package stays light).
"""
