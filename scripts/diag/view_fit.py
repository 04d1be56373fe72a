# Development aid (numpy + matplotlib): `mouthpose fit SCENE --export-ply X.ply`, then this plots
# the traced contour (magenta) and the posture arrow (green) over the cloud in the true mouth
# frame, and the depth along the contour against the truth.
# usage: python3 scripts/diag/view_fit.py SCENE_DIR X.ply OUT.png
import sys, json, numpy as np, matplotlib
matplotlib.use('Agg'); import matplotlib.pyplot as plt
def read_cply(p):
    b=open(p,'rb').read(); h=b.index(b'end_header\n')+11
    hdr=b[:h].decode(); n=int([l for l in hdr.split('\n') if l.startswith('element vertex')][0].split()[2])
    dt=np.dtype([('x','<f4'),('y','<f4'),('z','<f4'),('r','u1'),('g','u1'),('b','u1')])
    a=np.frombuffer(b[h:h+15*n],dtype=dt); return np.c_[a['x'],a['y'],a['z']].astype(float), np.c_[a['r'],a['g'],a['b']]
d=sys.argv[1]; t=json.load(open(d+'/truth.json')); P,C=read_cply(sys.argv[2])
n=np.array(t['normal']); c=np.array(t['centre_mm'])
x=np.array([1.0,0,0]); x-=n*x.dot(n); x/=np.linalg.norm(x); y=np.cross(n,x)
L=np.c_[(P-c)@x,(P-c)@y,(P-c)@n]
T=np.array(t['contour_mm']); Lt=np.c_[(T-c)@x,(T-c)@y,(T-c)@n]
red=(C[:,0]>210)&(C[:,2]<100); blue=(C[:,0]>150)&(C[:,2]>150); green=C[:,1]>150
fig,ax=plt.subplots(1,2,figsize=(16,7))
m=red&(np.abs(L[:,2])<60)
s=ax[0].scatter(L[m,0],L[m,1],c=L[m,2],s=3,cmap='jet',vmin=-15,vmax=8); plt.colorbar(s,ax=ax[0])
ax[0].plot(Lt[:,0],Lt[:,1],'k-',lw=1); ax[0].scatter(L[blue,0],L[blue,1],c='m',s=6); ax[0].scatter(L[green,0],L[green,1],c='g',s=4)
ax[0].set_aspect('equal'); ax[0].invert_yaxis(); ax[0].set_title(d.split('/')[-1])
# contour depth vs angle
ang=np.arctan2(L[blue,1],L[blue,0]); ax[1].scatter(np.degrees(ang),L[blue,2],c='m',s=8,label='est contour+curve')
at=np.arctan2(Lt[:,1],Lt[:,0]); ax[1].scatter(np.degrees(at),Lt[:,2],c='k',s=4,label='truth contour'); ax[1].legend(); ax[1].set_title('w along contour')
plt.tight_layout(); plt.savefig(sys.argv[3],dpi=65)
