import sys, time, logging
sys.path.insert(0,'/work/main')
import numpy as np
from emrec import Recognizer, load_dataset
from emrec.datasets import person_split
from tqdm import tqdm
ds = load_dataset('/work/shared/datasets/taiwanese')
r = Recognizer(model=None)
t=time.time()
feats = dict((s.path, p) for s, p in r.extract_all(ds.samples, progress=tqdm))
print('extract', time.time()-t, sum(1 for p in feats.values() if not hasattr(p,'values')), 'failed')
from collections import Counter
print(Counter(p.step+': '+p.reason[:40] for p in feats.values() if not hasattr(p,'values')).most_common(8))
accs=[]
for seed in range(int(sys.argv[1]) if len(sys.argv)>1 else 3):
    tr, te = person_split(ds, 0.55, seed)
    r.train(ds.subset(tr), features=feats, grouped=True, folds=5)
    rep = r.evaluate(ds.subset(te), features=feats)
    accs.append([rep.evaluations['distances'].accuracy, rep.evaluations['angles'].accuracy, rep.roi_accuracy['distances']['roi1'], rep.roi_accuracy['distances']['roi2']])
    print(seed, np.round(accs[-1],3), {n:(s['C'],s['gamma']) for n,s in r.model.svms.items() and {k:v.info() for k,v in r.model.svms.items()}.items()})
print('mean', np.round(np.mean(accs,0),3))
